"""The deployment's signing keys on disk: one current key signs, previous keys stay published, retired keys go.

A key directory (``UTM_SIGNING_KEYS_DIR``, default ``<data_dir>/signing``,
mode 0700) holds

- ``keyring.json``: every key's ``kid``, algorithm, state and times;
- ``<kid>.key.pem``: the private key of each key not yet retired (PKCS#8, mode 0600).

Keys are ES256 (ECDSA on P-256 with SHA-256), the JWS algorithm the ASTM
F3548 / InterUSS tooling verifies most commonly.  A ``kid`` is the key's
RFC 7638 JWK thumbprint, so anyone can recompute it from the public key.

States: ``current`` (exactly one; signs every new certificate), ``previous``
(signed certificates once, still published in the JWKS so they verify),
``retired`` (no longer published; its private key file is deleted; the
signed revocation list names it, so a verifier can say why a certificate
signed by it fails).  :func:`rotate` makes a new current key;
:func:`retire` retires a previous key once every certificate it signed has
expired (the caller says until when it signed: the registry knows).

Files are replaced atomically (write, fsync, rename), so a running service
that re-reads the keyring (:class:`utm.signing.jws.KeyringSigner`) sees the
old or the new one, never half of one.  Nothing here is home-made crypto:
keys come from ``cryptography``, JWKs from ``pyjwt``.
"""

from __future__ import annotations

import base64
import datetime as dt
import hashlib
import json
import os
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric import ec
from jwt.algorithms import ECAlgorithm

from utm.signing.errors import KeyringError

__all__ = [
    "ALGORITHM",
    "KEYRING_FILE",
    "KeyRecord",
    "KeyState",
    "Keyring",
    "init",
    "load",
    "public_jwk",
    "retire",
    "rotate",
    "thumbprint",
]

ALGORITHM = "ES256"
"""The JWS algorithm of every key (RFC 7518 section 3.4)."""
KEYRING_FILE = "keyring.json"
_FORMAT = 1

KeyState = Literal["current", "previous", "retired"]


@dataclass(frozen=True)
class KeyRecord:
    """One key of the keyring (times are aware UTC)."""

    kid: str
    alg: str
    state: KeyState
    created_at: dt.datetime
    deactivated_at: dt.datetime | None = None
    """When it stopped signing (a newer key became current)."""
    retired_at: dt.datetime | None = None

    def to_json(self) -> dict[str, Any]:
        return {
            "kid": self.kid,
            "alg": self.alg,
            "state": self.state,
            "created_at": self.created_at.isoformat(),
            "deactivated_at": None if self.deactivated_at is None else self.deactivated_at.isoformat(),
            "retired_at": None if self.retired_at is None else self.retired_at.isoformat(),
        }

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> KeyRecord:
        def t(v: Any) -> dt.datetime | None:
            return None if v is None else dt.datetime.fromisoformat(v).astimezone(dt.UTC)

        created = t(doc["created_at"])
        assert created is not None
        if doc["state"] not in ("current", "previous", "retired"):
            raise KeyringError(f"key {doc['kid']!r}: unknown state {doc['state']!r}")
        return cls(
            kid=str(doc["kid"]),
            alg=str(doc["alg"]),
            state=doc["state"],
            created_at=created,
            deactivated_at=t(doc.get("deactivated_at")),
            retired_at=t(doc.get("retired_at")),
        )


@dataclass(frozen=True)
class Keyring:
    """The keys of one directory, oldest first, and the private keys of those not retired."""

    directory: Path
    records: tuple[KeyRecord, ...]
    private_keys: dict[str, ec.EllipticCurvePrivateKey]

    @property
    def current(self) -> KeyRecord:
        """The one key that signs now."""
        (cur,) = (r for r in self.records if r.state == "current")
        return cur

    def current_private_key(self) -> ec.EllipticCurvePrivateKey:
        return self.private_keys[self.current.kid]

    def published(self) -> list[KeyRecord]:
        """Current and previous keys: what the JWKS publishes."""
        return [r for r in self.records if r.state != "retired"]

    def retired_kids(self) -> list[str]:
        return [r.kid for r in self.records if r.state == "retired"]

    def jwks(self) -> dict[str, Any]:
        """The JWK Set (RFC 7517) of every published public key, current key first."""
        keys = sorted(self.published(), key=lambda r: (r.state != "current", r.created_at))
        return {"keys": [public_jwk(self.private_keys[r.kid].public_key(), r.kid) for r in keys]}


def public_jwk(key: ec.EllipticCurvePublicKey, kid: str) -> dict[str, Any]:
    """The public JWK of ``key`` with its ``kid``, ``alg`` and ``use``."""
    jwk: dict[str, Any] = ECAlgorithm.to_jwk(key, as_dict=True)
    return {**jwk, "kid": kid, "alg": ALGORITHM, "use": "sig"}


def thumbprint(key: ec.EllipticCurvePublicKey) -> str:
    """RFC 7638 JWK thumbprint (SHA-256, base64url without padding) of an EC public key."""
    jwk = ECAlgorithm.to_jwk(key, as_dict=True)
    members = {name: jwk[name] for name in ("crv", "kty", "x", "y")}
    digest = hashlib.sha256(json.dumps(members, sort_keys=True, separators=(",", ":")).encode()).digest()
    return base64.urlsafe_b64encode(digest).rstrip(b"=").decode()


def _now(now: dt.datetime | None) -> dt.datetime:
    t = dt.datetime.now(dt.UTC) if now is None else now
    if t.tzinfo is None:
        raise KeyringError("times must be timezone-aware")
    return t.astimezone(dt.UTC)


def _write_atomic(path: Path, data: bytes, mode: int) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _key_path(directory: Path, kid: str) -> Path:
    return directory / f"{kid}.key.pem"


def _save(directory: Path, records: list[KeyRecord]) -> None:
    doc = {"format": _FORMAT, "algorithm": ALGORITHM, "keys": [r.to_json() for r in records]}
    _write_atomic(directory / KEYRING_FILE, (json.dumps(doc, indent=2) + "\n").encode(), 0o600)


def _new_key(directory: Path, now: dt.datetime) -> KeyRecord:
    key = ec.generate_private_key(ec.SECP256R1())
    kid = thumbprint(key.public_key())
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    _write_atomic(_key_path(directory, kid), pem, 0o600)
    return KeyRecord(kid=kid, alg=ALGORITHM, state="current", created_at=now)


def _read_records(directory: Path) -> list[KeyRecord]:
    path = directory / KEYRING_FILE
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise KeyringError(f"no signing keyring in {directory} (create one with `utm signing init`)") from None
    except (OSError, ValueError) as exc:
        raise KeyringError(f"cannot read {path}: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != _FORMAT or not isinstance(doc.get("keys"), list):
        raise KeyringError(f"{path} is not a utm keyring (format {_FORMAT})")
    try:
        return [KeyRecord.from_json(k) for k in doc["keys"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise KeyringError(f"{path}: malformed key record ({exc})") from None


def load(directory: Path) -> Keyring:
    """The keyring in ``directory``; :class:`KeyringError` if absent, malformed or missing a private key."""
    records = _read_records(directory)
    if sum(r.state == "current" for r in records) != 1:
        raise KeyringError(f"{directory / KEYRING_FILE}: exactly one key must be current")
    private: dict[str, ec.EllipticCurvePrivateKey] = {}
    for r in records:
        if r.state == "retired":
            continue
        path = _key_path(directory, r.kid)
        try:
            key = serialization.load_pem_private_key(path.read_bytes(), password=None)
        except (OSError, ValueError) as exc:
            raise KeyringError(f"key {r.kid}: cannot read {path}: {exc}") from None
        if not isinstance(key, ec.EllipticCurvePrivateKey) or not isinstance(key.curve, ec.SECP256R1):
            raise KeyringError(f"key {r.kid}: {path} is not a P-256 private key")
        if thumbprint(key.public_key()) != r.kid:
            raise KeyringError(f"key {r.kid}: {path} holds another key (thumbprint mismatch)")
        private[r.kid] = key
    return Keyring(directory=directory, records=tuple(records), private_keys=private)


def init(directory: Path, *, now: dt.datetime | None = None) -> Keyring:
    """Create ``directory`` (0700) with a first current key; :class:`KeyringError` if a keyring is there."""
    directory.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(directory, 0o700)
    if (directory / KEYRING_FILE).exists():
        raise KeyringError(f"{directory} already holds a keyring (use `utm signing rotate` for a new key)")
    _save(directory, [_new_key(directory, _now(now))])
    return load(directory)


def rotate(directory: Path, *, now: dt.datetime | None = None) -> Keyring:
    """A new current key; the current one becomes ``previous`` (still published, no longer signing)."""
    t = _now(now)
    records = _read_records(directory)
    new = _new_key(directory, t)
    kept = [replace(r, state="previous", deactivated_at=t) if r.state == "current" else r for r in records]
    _save(directory, [*kept, new])
    return load(directory)


def retire(directory: Path, kid: str, *, now: dt.datetime | None = None) -> Keyring:
    """Stop publishing previous key ``kid`` and delete its private key file.

    Only a ``previous`` key can retire (the current one must be rotated out
    first).  Whether every certificate it signed has expired is for the
    caller to check (:func:`utm.signing.retirement.retirable`).
    """
    t = _now(now)
    records = _read_records(directory)
    match = [r for r in records if r.kid == kid]
    if not match:
        raise KeyringError(f"no key {kid!r} in {directory}")
    if match[0].state != "previous":
        raise KeyringError(f"key {kid!r} is {match[0].state}; only a previous key can retire")
    _save(directory, [replace(r, state="retired", retired_at=t) if r.kid == kid else r for r in records])
    _key_path(directory, kid).unlink(missing_ok=True)
    return load(directory)
