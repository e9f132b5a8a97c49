"""Opening a zenoh session from one validated config: peer mode, explicit endpoints.

Defaults work on one machine with no router and expose nothing to the LAN: the app (the
hub) listens on tcp/127.0.0.1:7447 and every node connects there. Multicast scouting is
off, because it would announce the arm to the whole LAN and, on loopback-only endpoints,
finds nothing anyway. For several machines, listen on a LAN address on one side and
connect to it from the other. A session that listens off loopback needs a zenoh config
file (`--zenoh-config`) that makes every peer authenticate: user/password with a
credentials file, or TLS with client certificates (mTLS). The credentials are the bus's
token, the counterpart of the dashboard's token rule; zenoh refuses a peer without them,
so its commands never reach the arm.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import zenoh

from robograsp.bus.protocol import DEFAULT_PREFIX, Keys
from robograsp.errors import ConfigError

DEFAULT_HUB = "tcp/127.0.0.1:7447"
NODE_LISTEN = "tcp/127.0.0.1:0"
_LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "[::1]")


def _is_loopback_endpoint(endpoint: str) -> bool:
    # zenoh locators are proto/host:port[#config]; unix sockets never leave the machine.
    proto, _, rest = endpoint.partition("/")
    if proto == "unixsock-stream":
        return True
    host = rest.split("#")[0].rsplit(":", 1)[0]
    return host in _LOOPBACK_HOSTS


def _get(zcfg: zenoh.Config, key: str) -> object:
    try:
        return json.loads(zcfg.get_json(key))
    except (zenoh.ZError, ValueError):
        return None


def _check_exposed_config(path: Path, listen_override: tuple[str, ...]) -> None:
    """A config file whose session listens off loopback must make peers authenticate.

    A file that sets no listen endpoints gets zenoh's defaults (`tcp/[::]:0` for a peer,
    `tcp/[::]:7447` for a router: every interface), so it counts as off loopback too. The
    error names the file and the missing field, never a secret.
    """
    try:
        zcfg = zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError(f"--zenoh-config {path}: not a valid zenoh config: {exc}") from exc
    mode = _get(zcfg, "mode") or "peer"
    endpoints = list(listen_override)
    if not endpoints:
        listed = _get(zcfg, "listen/endpoints")
        if isinstance(listed, dict):  # per-mode endpoints: {router: [...], peer: [...]}
            listed = listed.get(mode)
        endpoints = [e for e in listed or [] if isinstance(e, str)]
    exposed = [e for e in endpoints if not _is_loopback_endpoint(e)]
    if mode == "client" or not exposed:
        return  # a client never listens; loopback endpoints stay on this machine
    where = ", ".join(exposed)
    usrpwd = _get(zcfg, "transport/auth/usrpwd") or {}
    tls = _get(zcfg, "transport/link/tls") or {}
    dictionary = usrpwd.get("dictionary_file") if isinstance(usrpwd, dict) else None
    if dictionary:
        if not Path(dictionary).is_file():
            raise ConfigError(f"--zenoh-config {path}: transport/auth/usrpwd/dictionary_file "
                              f"{dictionary} does not exist")
        return
    if isinstance(tls, dict) and tls.get("enable_mtls") and tls.get("root_ca_certificate"):
        return
    raise ConfigError(
        f"--zenoh-config {path}: this session listens on {where}, but the file makes no peer "
        "authenticate, so anyone on the network could command the arm. Set "
        "transport/auth/usrpwd/dictionary_file (a user:password file) or "
        "transport/link/tls with enable_mtls and root_ca_certificate (docs/protocol.md)")


def _check_endpoint(endpoint: str, option: str) -> None:
    proto, sep, rest = endpoint.partition("/")
    if not sep or not proto or not rest:
        raise ConfigError(f"{option}: {endpoint!r} is not a zenoh endpoint "
                          f"(e.g. tcp/192.168.1.20:7447)")


@dataclass(frozen=True)
class BusConfig:
    """How one process joins the bus.

    prefix: the key prefix (docs/protocol.md); listen / connect: zenoh endpoints
    (`tcp/HOST:PORT`); config_file: a zenoh JSON5 config read first (then listen/connect,
    when given, replace its endpoints).
    """

    prefix: str = DEFAULT_PREFIX
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: Path | None = None
    multicast_scouting: bool = False

    def __post_init__(self) -> None:
        Keys(self.prefix)  # validates the prefix
        for endpoint in self.listen:
            _check_endpoint(endpoint, "--zenoh-listen")
            if not _is_loopback_endpoint(endpoint) and self.config_file is None:
                raise ConfigError(
                    f"--zenoh-listen {endpoint}: listening off loopback lets anyone on the "
                    f"network reach the arm; give --zenoh-config FILE with user/password "
                    f"or mTLS authentication (docs/protocol.md)")
        for endpoint in self.connect:
            _check_endpoint(endpoint, "--zenoh-connect")
        if self.config_file is not None:
            if not Path(self.config_file).is_file():
                raise ConfigError(f"--zenoh-config: file not found: {self.config_file}")
            _check_exposed_config(Path(self.config_file), self.listen)

    @property
    def keys(self) -> Keys:
        return Keys(self.prefix)

    @staticmethod
    def hub(prefix: str = DEFAULT_PREFIX, listen: tuple[str, ...] = (),
            connect: tuple[str, ...] = (), config_file: Path | None = None) -> "BusConfig":
        """The app's side: listens on the default hub endpoint unless told otherwise."""
        if not listen and not connect and config_file is None:
            listen = (DEFAULT_HUB,)
        return BusConfig(prefix, listen, connect, config_file)

    @staticmethod
    def node(prefix: str = DEFAULT_PREFIX, listen: tuple[str, ...] = (),
             connect: tuple[str, ...] = (), config_file: Path | None = None) -> "BusConfig":
        """A node's side: connects to the default hub endpoint unless told otherwise, and
        listens on an ephemeral loopback port: zenoh peers do not forward between other
        peers, so nodes on one machine (the sim camera node following the sim arm node)
        reach each other directly once the hub's gossip tells them where."""
        if not listen and not connect and config_file is None:
            connect = (DEFAULT_HUB,)
        if not listen and config_file is None:
            listen = (NODE_LISTEN,)
        return BusConfig(prefix, listen, connect, config_file)


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    """The zenoh.Config for `cfg` (peer mode unless the config file says otherwise)."""
    if cfg.config_file is not None:
        zcfg = zenoh.Config.from_file(str(cfg.config_file))
    else:
        zcfg = zenoh.Config()
        zcfg.insert_json5("mode", json.dumps("peer"))
        zcfg.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
        # Without explicit listen endpoints a zenoh peer listens on every interface.
        zcfg.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    if cfg.config_file is not None and cfg.listen:
        zcfg.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    if cfg.connect:
        zcfg.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    return zcfg


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open a zenoh session; the caller owns it and must close() it."""
    try:
        return zenoh.open(zenoh_config(cfg))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh: cannot open a session with listen={list(cfg.listen)} "
                          f"connect={list(cfg.connect)}: {exc}") from exc
