"""The bus off loopback needs its token: zenoh user/password credentials.

A session that listens on the network must load a config file that makes every peer
authenticate (checked when the config is built, naming the file and the field). Then a real
`robograsp arm-node --sim` in its own process, listening with such a file, is tried by
peers with no credentials, a wrong password and the right one: only the last sees the arm
and moves it."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from robograsp.bus.protocol import ArmCommand, ArmState, Keys
from robograsp.bus.receiver import Inbox
from robograsp.bus.session import BusConfig, open_session
from robograsp.errors import ConfigError
from tests.teleop_app.conftest import free_port

REPO = Path(__file__).resolve().parents[2]
SECRET = "s3cret-bus-token"


def _write(path: Path, config: dict) -> Path:
    path.write_text(json.dumps(config))
    return path


def test_listening_on_the_network_needs_an_authenticating_config(tmp_path: Path) -> None:
    lan = "tcp/192.168.1.20:7447"
    bare = _write(tmp_path / "bare.json5", {"mode": "peer"})
    with pytest.raises(ConfigError, match=r"bare\.json5.*usrpwd/dictionary_file"):
        BusConfig(listen=(lan,), config_file=bare)
    # No listen endpoints in the file: zenoh's default listens on every interface.
    with pytest.raises(ConfigError, match=r"tcp/\[::\]:0"):
        BusConfig(config_file=bare)
    # A user/password for connecting is not enough: the listener must check others'.
    only_own = _write(tmp_path / "own.json5", {"transport": {"auth": {"usrpwd": {
        "user": "lab", "password": SECRET}}}})
    with pytest.raises(ConfigError, match="own.json5") as err:
        BusConfig(listen=(lan,), config_file=only_own)
    assert SECRET not in str(err.value)
    missing = _write(tmp_path / "missing.json5", {"transport": {"auth": {"usrpwd": {
        "dictionary_file": str(tmp_path / "nope.txt")}}}})
    with pytest.raises(ConfigError, match="nope.txt does not exist"):
        BusConfig(listen=(lan,), config_file=missing)

    creds = tmp_path / "credentials.txt"
    creds.write_text(f"operator:{SECRET}\n")
    auth = _write(tmp_path / "auth.json5", {"transport": {"auth": {"usrpwd": {
        "dictionary_file": str(creds)}}}})
    assert BusConfig(listen=(lan,), config_file=auth).config_file == auth
    # Loopback-only and client-mode sessions expose nothing, so need no credentials.
    assert BusConfig(listen=("tcp/127.0.0.1:7447",), config_file=bare).listen
    client = _write(tmp_path / "client.json5", {"mode": "client"})
    assert BusConfig(connect=(lan,), config_file=client).connect == (lan,)


def _peer(prefix: str, endpoint: str, tmp: Path, user: str | None, password: str | None):
    """An app-side session connecting to the arm node, with or without credentials."""
    if user is None:
        return open_session(BusConfig.node(prefix, connect=(endpoint,)))
    cfg = _write(tmp / f"peer-{user}-{uuid.uuid4().hex[:6]}.json5", {
        "listen": {"endpoints": []}, "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": user, "password": password}}}})
    return open_session(BusConfig.node(prefix, connect=(endpoint,), config_file=cfg))


def _arm_reachable(session, keys: Keys, seconds: float) -> tuple[bool, np.ndarray | None]:
    """Does this session hear the arm's state within `seconds`? Then command +0.2 rad on
    joint 1 and return whether the arm followed."""
    states: list[ArmState] = []
    inbox = Inbox(session, keys.arm_state("rg6"), lambda raw: ArmState.decode(raw, 6),
                  states.append)
    pub = session.declare_publisher(keys.arm_command("rg6"))
    try:
        deadline = time.monotonic() + seconds
        while not states and time.monotonic() < deadline:
            time.sleep(0.05)
        if not states:
            for i in range(20):  # commands from a peer that cannot see the arm
                pub.put(ArmCommand(np.full(6, 0.3), 0.0, i, time.time()).encode())
                time.sleep(0.01)
            return False, None
        target = states[-1].q + np.array([0.2, 0, 0, 0, 0, 0])
        deadline = time.monotonic() + 10.0
        seq = 0
        while abs(states[-1].q[0] - target[0]) > 0.01:
            assert time.monotonic() < deadline, "the authenticated peer's command was ignored"
            pub.put(ArmCommand(target, 0.0, seq, time.time()).encode())
            seq += 1
            time.sleep(0.01)
        return True, states[-1].q
    finally:
        pub.undeclare()
        inbox.close()


def test_only_a_peer_with_the_bus_credentials_reaches_the_arm(tmp_path: Path) -> None:
    # Loopback: tests send no packet off this machine, and zenoh checks the credentials on
    # every link, so a loopback listener proves what a LAN one would.
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    creds = tmp_path / "credentials.txt"
    creds.write_text(f"operator:{SECRET}\n")
    arm_cfg = _write(tmp_path / "arm.json5", {
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": str(creds)}}}})
    log = open(tmp_path / "arm-node.log", "w")
    node = subprocess.Popen(
        [sys.executable, "-m", "robograsp.cli", "arm-node", "--sim", "--task", "pick_big",
         "--zenoh-prefix", prefix, "--zenoh-listen", endpoint, "--zenoh-config",
         str(arm_cfg)],
        cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    keys = Keys(prefix)
    try:
        good = _peer(prefix, endpoint, tmp_path, "operator", SECRET)
        try:  # the node is up once the authenticated peer hears it
            reached, q_before = _arm_reachable(good, keys, 60.0)
            assert reached, (tmp_path / "arm-node.log").read_text()[-2000:]
        finally:
            good.close()
        for user, password in ((None, None), ("operator", "wrong-token"),
                               ("intruder", SECRET)):
            session = _peer(prefix, endpoint, tmp_path, user, password)
            try:
                reached, _ = _arm_reachable(session, keys, 2.0)
                assert not reached, f"a peer with user={user} reached the arm"
            finally:
                session.close()
        # Their commands (joints to 0.3 rad) never moved it: it is still where the
        # authenticated peer left it.
        good = _peer(prefix, endpoint, tmp_path, "operator", SECRET)
        try:
            states: list[ArmState] = []
            inbox = Inbox(good, keys.arm_state("rg6"),
                          lambda raw: ArmState.decode(raw, 6), states.append)
            deadline = time.monotonic() + 10.0
            while not states:
                assert time.monotonic() < deadline
                time.sleep(0.05)
            np.testing.assert_allclose(states[-1].q, q_before, atol=0.02)
            inbox.close()
        finally:
            good.close()
        assert node.poll() is None, "the arm node died"
    finally:
        node.terminate()
        node.wait(timeout=10)
        log.close()
