"""Compact JWS (RFC 7515) signing with the keyring's current key, and a signer that follows rotations.

The signature itself is pyjwt's ES256 (``cryptography`` underneath; the raw
``r || s`` form of RFC 7518 section 3.4).  The header segment is encoded once
per key and type, and claims are serialised compactly, because fleet
certification signs up to a million certificates in one request.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cryptography.hazmat.primitives.asymmetric import ec
from jwt.algorithms import ECAlgorithm

from utm.signing import keyring
from utm.signing.claims import encode_claims
from utm.signing.errors import KeyringError
from utm.signing.keyring import ALGORITHM, KEYRING_FILE, Keyring

__all__ = ["TYP_CERTIFICATE", "TYP_REVOCATIONS", "KeyringSigner", "Signer", "b64url"]

TYP_CERTIFICATE = "utm-certificate+jwt"
"""``typ`` header of a certificate JWS."""
TYP_REVOCATIONS = "utm-revocations+jwt"
"""``typ`` header of the signed revocation list."""

logger = logging.getLogger(__name__)

_ES256 = ECAlgorithm(ECAlgorithm.SHA256)


def b64url(data: bytes) -> str:
    """base64url without padding (RFC 7515 section 2)."""
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode("ascii")


@dataclass(frozen=True)
class Signer:
    """Signs JWS with one key (``kid``) for one issuer (``iss``)."""

    kid: str
    issuer: str
    private_key: ec.EllipticCurvePrivateKey = field(repr=False)
    _headers: dict[str, str] = field(default_factory=dict, repr=False, compare=False)

    def _header(self, typ: str) -> str:
        seg = self._headers.get(typ)
        if seg is None:
            doc = {"alg": ALGORITHM, "kid": self.kid, "typ": typ}
            seg = b64url(json.dumps(doc, separators=(",", ":")).encode())
            self._headers[typ] = seg
        return seg

    def sign(self, claims: Mapping[str, Any], *, typ: str = TYP_CERTIFICATE) -> str:
        """The compact JWS of ``claims`` (JSON, no NaN)."""
        return self.sign_payload(encode_claims(claims), typ=typ)

    def sign_payload(self, payload: bytes, *, typ: str = TYP_CERTIFICATE) -> str:
        """The compact JWS of an encoded payload (:func:`utm.signing.claims.encode_claims`)."""
        signing_input = f"{self._header(typ)}.{b64url(payload)}"
        signature = _ES256.sign(signing_input.encode("ascii"), self.private_key)
        return f"{signing_input}.{b64url(signature)}"


class KeyringSigner:
    """The current :class:`Signer` of a key directory, re-read when ``keyring.json`` changes.

    ``utm signing rotate`` in another process replaces the file atomically;
    the service notices within ``recheck_s`` and signs with the new key.
    Thread-safe.
    """

    def __init__(self, directory: Path, *, issuer: str, recheck_s: float = 1.0) -> None:
        self.directory = directory
        self.issuer = issuer
        self.recheck_s = recheck_s
        self._lock = threading.Lock()
        self._stamp: tuple[int, int, int] | None = None
        self._checked = -float("inf")
        self._keyring: Keyring | None = None
        self._signer: Signer | None = None
        self._refresh(force=True)

    def _file_stamp(self) -> tuple[int, int, int]:
        st = os.stat(self.directory / KEYRING_FILE)
        return (st.st_ino, st.st_mtime_ns, st.st_size)

    def _refresh(self, *, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._checked < self.recheck_s:
            return
        self._checked = now
        try:
            stamp = self._file_stamp()
            if stamp == self._stamp and self._keyring is not None:
                return
            ring = keyring.load(self.directory)
        except (OSError, KeyringError) as exc:
            if self._keyring is None:
                raise KeyringError(str(exc)) from exc
            # A broken edit of the directory must not stop certification: keep the last good keyring.
            logger.error(
                "signing keyring %s unreadable, still signing with key %s: %s",
                self.directory,
                self._keyring.current.kid,
                exc,
            )
            return
        self._keyring = ring
        self._signer = Signer(ring.current.kid, self.issuer, ring.current_private_key())
        self._stamp = stamp
        logger.info("signing with key %s of %s", ring.current.kid, self.directory)

    def keyring(self) -> Keyring:
        """The keyring as of the last check (at most ``recheck_s`` old)."""
        with self._lock:
            self._refresh()
            assert self._keyring is not None
            return self._keyring

    def signer(self) -> Signer:
        """The signer of the current key (at most ``recheck_s`` old)."""
        with self._lock:
            self._refresh()
            assert self._signer is not None
            return self._signer
