"""A self-signed certificate for the headset page: WebXR needs a secure context.

Generated once (first run) and reused, so the headset only has to accept it once.
"""

from __future__ import annotations

import datetime
import ipaddress
import socket
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

DEFAULT_CERT_DIR = Path.home() / ".config" / "robograsp" / "xr-cert"


def _default_route_interface() -> str | None:
    """The interface of the IPv4 default route (Linux: /proc/net/route)."""
    try:
        lines = Path("/proc/net/route").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        if len(fields) > 1 and fields[1] == "00000000":
            return fields[0]
    return None


def _interface_ipv4(name: str) -> str | None:
    """An interface's IPv4 address by ioctl (SIOCGIFADDR); nothing goes on the network."""
    import fcntl
    import struct

    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            packed = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name.encode()[:15]))
    except OSError:
        return None
    return socket.inet_ntoa(packed[20:24])


def lan_ip() -> str | None:
    """This machine's address on its default route's interface, if it has one (for the
    URLs printed at start). Read from the interface, not found by connecting a socket
    somewhere: the app opens no connection it does not need."""
    name = _default_route_interface()
    address = _interface_ipv4(name) if name is not None else None
    if address is None or ipaddress.ip_address(address).is_loopback:
        return None
    return address


def _local_names() -> tuple[list[str], list[str]]:
    names = ["localhost", socket.gethostname()]
    ips = ["127.0.0.1", "::1"]
    lan = lan_ip()
    if lan is not None:
        ips.append(lan)
    return names, ips


def ensure_certificate(cert_dir: Path = DEFAULT_CERT_DIR, extra_host: str | None = None
                       ) -> tuple[Path, Path]:
    """Return (cert.pem, key.pem), creating a self-signed pair on first use."""
    cert_path, key_path = cert_dir / "cert.pem", cert_dir / "key.pem"
    if cert_path.is_file() and key_path.is_file():
        return cert_path, key_path
    cert_dir.mkdir(parents=True, exist_ok=True)
    key = ec.generate_private_key(ec.SECP256R1())
    names, ips = _local_names()
    if extra_host:
        try:
            ipaddress.ip_address(extra_host)
            ips.append(extra_host)
        except ValueError:
            names.append(extra_host)
    san = [x509.DNSName(n) for n in dict.fromkeys(names)] + [
        x509.IPAddress(ipaddress.ip_address(i)) for i in dict.fromkeys(ips)]
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "RoboGrasp teleop (self-signed)")])
    now = datetime.datetime.now(datetime.timezone.utc)
    cert = (x509.CertificateBuilder().subject_name(subject).issuer_name(subject)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(days=1))
            .not_valid_after(now + datetime.timedelta(days=825))
            .add_extension(x509.SubjectAlternativeName(san), critical=False)
            .sign(key, hashes.SHA256()))
    key_path.write_bytes(key.private_bytes(serialization.Encoding.PEM,
                                           serialization.PrivateFormat.PKCS8,
                                           serialization.NoEncryption()))
    key_path.chmod(0o600)
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert_path, key_path
