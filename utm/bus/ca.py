"""A deployment's certificate authority and the certificates it issues (X.509 with ``cryptography``).

Nothing here is home-made crypto: keys are EC P-256 (``cryptography``'s
``ec.generate_private_key``), certificates are X.509 v3 signed with
ECDSA-SHA256, and the TLS handshake that checks them is Zenoh's (rustls).

- :func:`create_ca` makes a self-signed CA (``BasicConstraints(ca=True,
  path_length=0)``, ``keyCertSign``/``cRLSign``).
- :func:`issue` makes a leaf certificate signed by the CA: a **server**
  certificate for a router (SANs for its hosts and IPs, ``serverAuth``) or a
  **client** certificate for a bus identity (``clientAuth``), whose subject
  common name is what the router's access control matches
  (``subjects.cert_common_names``).

Private keys are written only with :func:`write_private`, which creates the
file with mode 0600 before any byte is written.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import secrets
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

__all__ = [
    "Authority",
    "Leaf",
    "create_ca",
    "issue",
    "load_authority",
    "new_serial",
    "write_private",
    "write_public",
]


@dataclass(frozen=True)
class Authority:
    """A CA: its private key and its self-signed certificate."""

    key: ec.EllipticCurvePrivateKey
    cert: x509.Certificate

    @property
    def cert_pem(self) -> bytes:
        return self.cert.public_bytes(serialization.Encoding.PEM)


@dataclass(frozen=True)
class Leaf:
    """An issued certificate and its private key (PEM), with what the registry records of it."""

    serial: str
    """Hex of the X.509 serial number (16 hex digits)."""
    common_name: str
    not_before: dt.datetime
    not_after: dt.datetime
    cert_pem: bytes
    key_pem: bytes


def new_serial() -> int:
    """A random positive 64-bit serial number (RFC 5280 asks for unpredictable, at most 20 octets)."""
    return secrets.randbits(63) | (1 << 62)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _key_usage(*, signs_certificates: bool) -> x509.KeyUsage:
    """Digital signatures only, plus certificate and CRL signing for a CA."""
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=signs_certificates,
        crl_sign=signs_certificates,
        encipher_only=False,
        decipher_only=False,
    )


def create_ca(name: str, *, days: float = 3650.0, now: dt.datetime | None = None) -> tuple[Authority, bytes]:
    """A new self-signed EC P-256 CA called ``name``; returns it and its private key as PEM."""
    now = now or dt.datetime.now(dt.UTC)
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name(
        [x509.NameAttribute(NameOID.COMMON_NAME, name), x509.NameAttribute(NameOID.ORGANIZATION_NAME, "utm")]
    )
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(new_serial())
        .not_valid_before(now - dt.timedelta(minutes=5))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(_key_usage(signs_certificates=True), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
        .sign(key, hashes.SHA256())
    )
    return Authority(key, cert), _key_pem(key)


def load_authority(cert_pem: bytes, key_pem: bytes) -> Authority:
    """The CA from its PEM files."""
    key = serialization.load_pem_private_key(key_pem, password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError("the CA key is not an EC private key")
    return Authority(key, x509.load_pem_x509_certificate(cert_pem))


def _san(hosts: Sequence[str]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def issue(
    ca: Authority,
    common_name: str,
    *,
    server_hosts: Sequence[str] = (),
    client: bool = True,
    not_before: dt.datetime | None = None,
    not_after: dt.datetime | None = None,
    days: float = 7.0,
    serial: int | None = None,
) -> Leaf:
    """A leaf certificate for ``common_name`` signed by ``ca``.

    ``server_hosts`` (names or IP addresses) make it a server certificate with
    those SANs (``serverAuth``); ``client`` adds ``clientAuth``.  Validity runs
    from ``not_before`` (default: now minus 5 minutes of clock skew) to
    ``not_after`` (default: ``days`` after now).
    """
    now = dt.datetime.now(dt.UTC)
    # X.509 times have whole seconds: round here so the registry records what the certificate says.
    start = (not_before or now - dt.timedelta(minutes=5)).replace(microsecond=0)
    end = (not_after or now + dt.timedelta(days=days)).replace(microsecond=0)
    if end <= start:
        raise ValueError("not_after must be after not_before")
    serial = serial if serial is not None else new_serial()
    key = ec.generate_private_key(ec.SECP256R1())
    usages = []
    if server_hosts:
        usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
    if client:
        usages.append(ExtendedKeyUsageOID.CLIENT_AUTH)
    if not usages:
        raise ValueError("a certificate must be for a server, a client or both")
    builder = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
        .issuer_name(ca.cert.subject)
        .public_key(key.public_key())
        .serial_number(serial)
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(_key_usage(signs_certificates=False), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca.key.public_key()), critical=False)
    )
    if server_hosts:
        builder = builder.add_extension(x509.SubjectAlternativeName(_san(server_hosts)), critical=False)
    cert = builder.sign(ca.key, hashes.SHA256())
    return Leaf(
        serial=f"{serial:016x}",
        common_name=common_name,
        not_before=start,
        not_after=end,
        cert_pem=cert.public_bytes(serialization.Encoding.PEM),
        key_pem=_key_pem(key),
    )


def write_private(path: Path, data: bytes) -> None:
    """Write a private key: the file is created 0600 (never readable by others, not even briefly)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, data)
    finally:
        os.close(fd)


def write_public(path: Path, data: bytes) -> None:
    """Write a certificate (public)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
