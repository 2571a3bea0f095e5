"""A throw-away certificate authority for the Spot emulator (package ``cryptography``, extra ``spot``).

The SDK pins the robot's CA (``bosdyn/client/resources/robot.pem``) and connects to every service
with ``grpc.ssl_target_name_override`` set to the service's *authority* (``auth.spot.robot``,
``id.spot.robot``, ``api.spot.robot``; ``bosdyn/client/robot.py`` ``_bootstrap_service_authorities``
and ``bosdyn/client/channel.py`` ``create_secure_channel``). So the emulator's server certificate
names ``*.spot.robot`` and is signed by a CA the client loads through
``create_standard_sdk(..., cert_resource_glob=...)`` — the hook the SDK offers for exactly this.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from flamectl.errors import HardwareError

#: Host names the server certificate is valid for (the SDK's authorities, plus loopback).
AUTHORITIES = ("*.spot.robot", "api.spot.robot", "auth.spot.robot", "id.spot.robot", "localhost")


@dataclass(frozen=True)
class ServerCredentials:
    """PEM bytes of the CA certificate (for the client) and the server's key and certificate chain."""

    ca_pem: bytes
    key_pem: bytes
    cert_pem: bytes


def make_credentials(days: int = 2) -> ServerCredentials:
    """A fresh CA and a server certificate signed by it, valid for ``days`` days."""
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID
    except ImportError as err:
        msg = "the Spot emulator needs 'cryptography': install the 'spot' extra (pip install 'flamectl[spot]')"
        raise HardwareError(msg) from err

    now = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=5)  # tolerate small clock offsets
    until = now + dt.timedelta(days=days)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "flamectl Spot emulator test CA")])
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(until)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    san = [x509.DNSName(a) for a in AUTHORITIES]
    san.append(x509.IPAddress(ipaddress.ip_address("127.0.0.1")))
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "api.spot.robot")]))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now)
        .not_valid_after(until)
        .add_extension(x509.SubjectAlternativeName(san), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    pem = serialization.Encoding.PEM
    return ServerCredentials(
        ca_pem=ca_cert.public_bytes(pem),
        key_pem=key.private_bytes(
            pem, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        ),
        cert_pem=cert.public_bytes(pem),
    )


def write_private(path: Path, data: bytes) -> None:
    """Write ``data`` atomically to ``path``, readable by its owner only."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
