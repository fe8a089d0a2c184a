"""OAuth 2 JWT access tokens (RFC 9068 style, as ASTM F3548 USSs and the InterUSS tools use them).

A token is accepted when, checked by :mod:`jwt` (PyJWT) against the configured JWKS:

- its header ``alg`` is ``RS256`` or ``ES256`` (``none``, ``HS*`` and every other algorithm are refused
  before any key is looked at), and its ``kid`` names a key of the JWKS whose type fits the algorithm;
- the signature verifies;
- ``iss`` is the configured issuer, ``aud`` is (or contains) the configured audience, ``sub`` is present;
- ``exp`` is present, not past, and at most ``max_lifetime_s`` (1 h) after ``iat`` and after now
  (``nbf`` and ``iat``, when present, are not in the future); all with ``leeway_s`` of clock skew;
- it grants exactly one utm role scope (``scope``, space-separated, or ``scp``, a list):

  =================  =========  ==============================================================
  scope              role       notes
  =================  =========  ==============================================================
  ``utm.admin``      admin
  ``utm.authority``  authority
  ``utm.operator``   operator   the token names its operator in the ``utm_operator`` claim
                                (``UTM_JWT_OPERATOR_CLAIM``), an id registered in ``/v1/operators``
  ``utm.auditor``    auditor
  =================  =========  ==============================================================

  Other scopes are ignored (a token may carry scopes for other services).

A bad token is an :class:`~utm.errors.AuthenticationError` (401); a good token that grants no utm role,
or more than one, or an operator token without a valid operator claim, is a
:class:`~utm.errors.PermissionDeniedError` (403, RFC 6750's ``insufficient_scope``).

The JWKS comes from a file (re-read when it changes: replace it atomically to rotate keys) or an
``https://`` URL (``http://`` only on loopback), fetched with :class:`jwt.PyJWKClient`: cached for
``jwks_cache_s``, refetched when a token names an unknown ``kid`` (at most once per ``jwks_cache_s``
/ 10, between 1 and 30 s), each fetch bounded by ``jwks_timeout_s``; after a failed fetch tokens are
refused for that same interval without fetching again.  Identity and revocation are the access table's
business (:mod:`utm.registry.keys`), not this module's.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import os
import re
import threading
import time
import urllib.parse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Protocol

import jwt
from jwt import PyJWK, PyJWKClient, PyJWKSet

from utm.errors import AuthenticationError, PermissionDeniedError
from utm.settings import Settings
from utm.wire.messages import ID_PATTERN

__all__ = [
    "ALGORITHMS",
    "MAX_TOKEN_LIFETIME_S",
    "SCOPE_ROLES",
    "FileJwks",
    "TokenClaims",
    "TokenVerifier",
    "UrlJwks",
    "looks_like_jwt",
    "verifier_from_settings",
]

logger = logging.getLogger(__name__)

ALGORITHMS: Final = ("RS256", "ES256")
"""The only signature algorithms accepted."""
MAX_TOKEN_LIFETIME_S: Final = 3600.0
"""Longest ``exp - iat`` (and ``exp - now``) accepted, in seconds."""
SCOPE_ROLES: Final = {
    "utm.admin": "admin",
    "utm.authority": "authority",
    "utm.operator": "operator",
    "utm.auditor": "auditor",
}
"""OAuth scope -> utm role."""
_KEY_TYPES: Final = {"RS256": "RSA", "ES256": "EC"}
_SEGMENT = r"[A-Za-z0-9_-]+"
_JWT_SHAPE: Final = re.compile(rf"^{_SEGMENT}\.{_SEGMENT}\.[A-Za-z0-9_-]*$")  # unsigned (alg none): empty third
_OPERATOR_ID: Final = re.compile(ID_PATTERN)
MAX_TOKEN_LENGTH: Final = 8192
"""Longer bearer values are refused unread."""


def looks_like_jwt(secret: str) -> bool:
    """Is this bearer value shaped like a JWS compact token (three base64url segments, the last maybe empty)?

    API keys start with ``utm_`` and contain no dot, so the two never look alike.
    """
    return len(secret) <= MAX_TOKEN_LENGTH and _JWT_SHAPE.match(secret) is not None


@dataclass(frozen=True, slots=True)
class TokenClaims:
    """What a verified token says about its caller."""

    issuer: str
    subject: str
    role: str
    operator_id: str | None
    valid_until: float
    """Unix time (s) after which the token is no longer accepted (``exp`` + leeway)."""


class JwksSource(Protocol):
    def signing_key(self, kid: str) -> PyJWK:
        """The JWKS key with this ``kid``; :class:`AuthenticationError` when there is none."""
        ...


class FileJwks:
    """A JWKS read from a JSON file, re-read whenever the file's size, mtime or inode changes.

    A file that cannot be read or parsed refuses every token (fails closed) until it is fixed: keeping the
    old keys would keep a key that was removed because it leaked.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._stamp: tuple[int, int, int] | None = None
        self._keys: PyJWKSet | None = None
        self._error = "not read yet"

    def _load(self) -> PyJWKSet:
        try:
            st = os.stat(self.path)
        except OSError as exc:
            raise AuthenticationError(f"the token keys (JWKS file) cannot be read: {exc.strerror}") from None
        stamp = (st.st_ino, st.st_size, st.st_mtime_ns)
        with self._lock:
            if stamp != self._stamp:
                self._stamp = stamp
                try:
                    self._keys, self._error = PyJWKSet.from_dict(json.loads(self.path.read_bytes())), ""
                except (OSError, ValueError, TypeError, jwt.PyJWTError) as exc:
                    self._keys, self._error = None, f"{type(exc).__name__}: {exc}"
                    logger.warning("JWKS file %s is unusable, every token is refused: %s", self.path, self._error)
            if self._keys is None:
                raise AuthenticationError("the token keys (JWKS file) are unusable; see the service log")
            return self._keys

    def signing_key(self, kid: str) -> PyJWK:
        for key in self._load().keys:
            if key.key_id == kid:
                return key
        raise AuthenticationError(f"no key with kid {kid!r} in the JWKS")


def _check_url(url: str) -> None:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme == "https":
        return
    host = parts.hostname or ""
    try:
        loopback = host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = False
    if parts.scheme != "http" or not loopback:
        raise ValueError(f"jwt_jwks: a JWKS URL must be https:// (http:// only on loopback), got {url!r}")


class UrlJwks:
    """A JWKS fetched from a URL with :class:`jwt.PyJWKClient` (cached, bounded fetch time).

    After a failed fetch, tokens are refused at once for ``retry_s`` instead of each trying again, and
    a request waits at most ``timeout_s`` for another's fetch: an unreachable authorization server
    cannot tie up the worker threads that API keys need too.
    """

    def __init__(self, url: str, *, cache_s: float = 300.0, timeout_s: float = 5.0) -> None:
        _check_url(url)
        self.url = url
        self.timeout_s = timeout_s
        self.retry_s = max(1.0, min(30.0, cache_s / 10))
        self._client = PyJWKClient(
            url, cache_jwk_set=True, lifespan=cache_s, timeout=timeout_s, cooldown_duration=self.retry_s
        )
        # One fetch at a time: concurrent first requests wait for it instead of each fetching.
        self._lock = threading.Lock()
        self._failed_until = 0.0

    def _unreachable(self) -> AuthenticationError:
        return AuthenticationError("the token keys (JWKS URL) cannot be fetched now")

    def signing_key(self, kid: str) -> PyJWK:
        if time.monotonic() < self._failed_until:
            raise self._unreachable()
        if not self._lock.acquire(timeout=self.timeout_s):
            raise self._unreachable()
        try:
            return self._client.get_signing_key(kid)
        except jwt.PyJWKClientConnectionError as exc:
            self._failed_until = time.monotonic() + self.retry_s
            logger.warning("JWKS %s unreachable (tokens refused for %.0f s): %s", self.url, self.retry_s, exc)
            raise self._unreachable() from None
        except jwt.PyJWKClientError:
            raise AuthenticationError(f"no key with kid {kid!r} in the JWKS") from None
        except jwt.PyJWTError as exc:  # a JWKS document with no usable key
            logger.warning("JWKS %s is unusable: %s", self.url, exc)
            raise AuthenticationError("the token keys (JWKS URL) are unusable; see the service log") from None
        finally:
            self._lock.release()


def _scopes(claims: dict[str, Any]) -> set[str]:
    raw = claims.get("scope", claims.get("scp"))
    if isinstance(raw, str):
        return set(raw.split())
    if isinstance(raw, list) and all(isinstance(s, str) for s in raw):
        return set(raw)
    return set()


def _bad(message: str) -> AuthenticationError:
    return AuthenticationError(f"invalid access token: {message}")


class TokenVerifier:
    """Checks access tokens against one issuer, one audience and one JWKS."""

    def __init__(
        self,
        jwks: JwksSource,
        *,
        issuer: str,
        audience: str,
        max_lifetime_s: float = MAX_TOKEN_LIFETIME_S,
        leeway_s: float = 10.0,
        operator_claim: str = "utm_operator",
        clock: Callable[[], float] = time.time,
    ) -> None:
        if not issuer or not audience:
            raise ValueError("a token verifier needs an issuer and an audience")
        if not 0 < max_lifetime_s <= MAX_TOKEN_LIFETIME_S:
            raise ValueError(f"max_lifetime_s must be in (0, {MAX_TOKEN_LIFETIME_S:g}]")
        self.jwks = jwks
        self.issuer = issuer
        self.audience = audience
        self.max_lifetime_s = max_lifetime_s
        self.leeway_s = leeway_s
        self.operator_claim = operator_claim
        self._clock = clock

    def verify(self, token: str) -> TokenClaims:
        """The caller named by ``token``; raises :class:`AuthenticationError` or :class:`PermissionDeniedError`."""
        if not looks_like_jwt(token):
            raise _bad("not a JWS compact token")
        try:
            header = jwt.get_unverified_header(token)
        except jwt.PyJWTError:
            raise _bad("its header is not valid JSON") from None
        alg = header.get("alg")
        if alg not in ALGORITHMS:
            raise _bad(f"algorithm {alg!r} is not accepted (only {' or '.join(ALGORITHMS)})")
        kid = header.get("kid")
        if not isinstance(kid, str) or not kid:
            raise _bad("its header names no key (kid)")
        key = self.jwks.signing_key(kid)
        if key.key_type != _KEY_TYPES[alg] or key.algorithm_name != alg:
            raise _bad(f"key {kid!r} is a {key.algorithm_name} key, the token says {alg}")
        try:
            claims: dict[str, Any] = jwt.decode(
                token,
                key.key,
                algorithms=[alg],
                audience=self.audience,
                issuer=self.issuer,
                leeway=self.leeway_s,
                options={"require": ["exp", "iss", "aud", "sub"]},
            )
        except jwt.ExpiredSignatureError:
            raise _bad("it has expired") from None
        except jwt.InvalidAudienceError:
            raise _bad(f"its audience (aud) is not {self.audience!r}") from None
        except jwt.InvalidIssuerError:
            raise _bad(f"its issuer (iss) is not {self.issuer!r}") from None
        except jwt.MissingRequiredClaimError as exc:
            raise _bad(f"it has no {exc.claim!r} claim") from None
        except jwt.ImmatureSignatureError:
            raise _bad("it is not valid yet (nbf or iat in the future)") from None
        except jwt.InvalidSignatureError:
            raise _bad("its signature does not verify") from None
        except jwt.PyJWTError as exc:
            raise _bad(str(exc) or type(exc).__name__) from None
        return self._claims(claims)

    def _claims(self, claims: dict[str, Any]) -> TokenClaims:
        exp, iat, sub, iss = claims["exp"], claims.get("iat"), claims["sub"], claims["iss"]
        if iat is not None and exp - iat > self.max_lifetime_s:
            raise _bad(f"it lives {exp - iat:.0f} s (exp - iat); at most {self.max_lifetime_s:.0f} s are accepted")
        if exp - self._clock() > self.max_lifetime_s + self.leeway_s:
            raise _bad(f"it expires more than {self.max_lifetime_s:.0f} s from now")
        if not isinstance(sub, str) or not 0 < len(sub) <= 255:
            raise _bad("its subject (sub) must be a string of 1 to 255 characters")
        if not isinstance(iss, str) or len(iss) > 512:
            raise _bad("its issuer (iss) is too long")
        roles = {SCOPE_ROLES[s] for s in _scopes(claims) if s in SCOPE_ROLES}
        if len(roles) != 1:
            granted = "none" if not roles else ", ".join(sorted(roles))
            raise PermissionDeniedError(
                f"the token must grant exactly one utm scope ({', '.join(SCOPE_ROLES)}); it grants {granted}"
            )
        (role,) = roles
        operator_id = None
        if role == "operator":
            operator_id = claims.get(self.operator_claim)
            if not isinstance(operator_id, str) or not _OPERATOR_ID.match(operator_id):
                raise PermissionDeniedError(
                    f"a utm.operator token must name its operator id in the {self.operator_claim!r} claim"
                )
        return TokenClaims(
            issuer=iss, subject=sub, role=role, operator_id=operator_id, valid_until=float(exp) + self.leeway_s
        )


def verifier_from_settings(settings: Settings) -> TokenVerifier | None:
    """The verifier ``settings`` configure (``UTM_JWT_*``), or ``None`` when tokens are off (no JWKS)."""
    source = settings.jwt_jwks
    if not source:
        return None
    jwks: JwksSource
    if source.startswith(("https://", "http://")):
        jwks = UrlJwks(source, cache_s=settings.jwt_jwks_cache_s, timeout_s=settings.jwt_jwks_timeout_s)
    else:
        jwks = FileJwks(Path(source))
    return TokenVerifier(
        jwks,
        issuer=settings.jwt_issuer or "",
        audience=settings.jwt_audience or "",
        max_lifetime_s=settings.jwt_max_lifetime_s,
        leeway_s=settings.jwt_leeway_s,
        operator_claim=settings.jwt_operator_claim,
    )
