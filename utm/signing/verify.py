"""Offline verification of a certificate JWS: what ``utm certificates verify`` runs.

Given the JWS, the deployment's JWK Set and (optionally) its signed
revocation list, with no call to the service, in this order:

1. the header: ``alg`` ES256, ``typ`` ``utm-certificate+jwt``, a ``kid``;
2. the key: ``kid`` is in the JWK Set (if the revocation list names it
   retired, that is the reason given);
3. the signature, with pyjwt;
4. the claims' layout (``format``) and the formula: its name **and** version
   must be one this utm knows (:data:`utm.core.FORMULAS`);
5. the numbers: the radius is recomputed from the claimed inputs with
   :mod:`utm.core` and must agree bit for bit (``r_v``, ``r_e``, ``r_s``,
   ``r_s_plus_r_o``, condition (iii), a UAV obstacle's ``v_o``, formula 2's
   ``n_max`` from the stated risk, the age bound and the run probability,
   and ``inputs_hash``), so even a validly signed certificate cannot claim a
   number its inputs do not give;
6. the validity window ``nbf <= at < exp``;
7. revocation: the list's own signature, issuer and freshness
   (``at < exp`` of the list), then whether it names the certificate
   revoked at or before ``at``.

The first failing check is the verdict's reason; every check that ran is
listed.  Pure: the JWK Set and the revocation list come in as values.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import jwt
from jwt.api_jws import PyJWS

from utm.core import (
    FORMULA_1,
    FORMULA_2,
    FORMULAS,
    RadiusInputs,
    certify,
    certify_held_age,
    filtered_rate_bound,
    n_max_for_risk,
    packets_per_hour,
    run_probability_bound,
)
from utm.errors import DomainError
from utm.signing.claims import CLAIMS_FORMAT, canonical
from utm.signing.jws import TYP_CERTIFICATE, TYP_REVOCATIONS
from utm.signing.keyring import ALGORITHM

__all__ = ["INPUT_FIELDS", "Check", "RevocationList", "Verdict", "read_revocation_list", "verify_certificate"]

INPUT_FIELDS = ("r_m", "l", "v_m", "b", "v_b", "r_o", "v_o", "b_o", "v_bo", "T_s", "tau_dm", "theta_m")
"""The radius inputs a certificate's ``inputs`` must hold (every field of :class:`utm.core.RadiusInputs`)."""


class _InvalidError(Exception):
    def __init__(self, check: str, reason: str) -> None:
        super().__init__(reason)
        self.check = check
        self.reason = reason


@dataclass(frozen=True)
class Check:
    """One check that ran: its name, whether it passed, and what it found."""

    name: str
    ok: bool
    detail: str


@dataclass
class Verdict:
    """The outcome: ``valid``, the first failure's ``reason``, every check, and the claims if they were read."""

    valid: bool = False
    reason: str | None = None
    checks: list[Check] = field(default_factory=list)
    claims: dict[str, Any] | None = None
    kid: str | None = None

    def passed(self, name: str, detail: str) -> None:
        self.checks.append(Check(name, True, detail))


@dataclass(frozen=True)
class RevocationList:
    """A verified revocation list: revoked certificate ids with their revocation times, and retired kids."""

    issuer: str
    issued_at: dt.datetime
    expires_at: dt.datetime
    revoked: dict[str, dt.datetime]
    retired_kids: frozenset[str]


def _utc(ts: Any, what: str) -> dt.datetime:
    if isinstance(ts, bool) or not isinstance(ts, int | float) or not math.isfinite(ts):
        raise _InvalidError("claims", f"{what} is not a NumericDate: {ts!r}")
    try:
        return dt.datetime.fromtimestamp(ts, dt.UTC)
    except (OverflowError, OSError, ValueError):
        raise _InvalidError("claims", f"{what} is out of range: {ts!r}") from None


def _jwks_keys(jwks: Mapping[str, Any]) -> dict[str, Mapping[str, Any]]:
    keys = jwks.get("keys")
    if not isinstance(keys, list):
        raise DomainError("jwks", "not a JWK Set: no 'keys' list")
    return {str(k["kid"]): k for k in keys if isinstance(k, Mapping) and "kid" in k}


def _signed_payload(
    token: str, jwks: Mapping[str, Any], *, typ: str, retired: frozenset[str], what: str, fmt: int = CLAIMS_FORMAT
) -> tuple[str, dict[str, Any]]:
    """Header, key and signature checks; the kid and the decoded claims."""
    try:
        header = jwt.get_unverified_header(token)
    except jwt.PyJWTError as exc:
        raise _InvalidError("header", f"{what} is not a compact JWS: {exc}") from None
    if header.get("alg") != ALGORITHM:
        raise _InvalidError("header", f"{what}: algorithm {header.get('alg')!r}, expected {ALGORITHM}")
    if header.get("typ") != typ:
        raise _InvalidError("header", f"{what}: typ {header.get('typ')!r}, expected {typ!r}")
    kid = header.get("kid")
    if not isinstance(kid, str) or not kid:
        raise _InvalidError("header", f"{what} has no kid")
    keys = _jwks_keys(jwks)
    if kid not in keys:
        if kid in retired:
            raise _InvalidError("key", f"{what} is signed by key {kid}, which is retired (no longer published)")
        raise _InvalidError(
            "key",
            f"{what} is signed by key {kid}, which is not in the JWK Set "
            "(unknown, or retired after its certificates expired)",
        )
    try:
        key = jwt.PyJWK(dict(keys[kid]), algorithm=ALGORITHM)
        decoded = PyJWS().decode_complete(token, key=key, algorithms=[ALGORITHM])
    except jwt.InvalidSignatureError:
        raise _InvalidError("signature", f"{what}: the signature does not verify with key {kid}") from None
    except jwt.PyJWTError as exc:
        raise _InvalidError("signature", f"{what}: {exc}") from None
    try:
        claims = json.loads(decoded["payload"])
    except ValueError as exc:
        raise _InvalidError("claims", f"{what}: payload is not JSON: {exc}") from None
    if not isinstance(claims, dict):
        raise _InvalidError("claims", f"{what}: payload is not a JSON object")
    if claims.get("format") != fmt:
        raise _InvalidError("claims", f"{what}: claims format {claims.get('format')!r}, this utm reads {fmt} here")
    return kid, claims


def read_revocation_list(token: str, jwks: Mapping[str, Any]) -> RevocationList:
    """Verify and read a revocation list JWS; :class:`utm.errors.DomainError` (field ``revocations``) if bad."""
    try:
        _, claims = _signed_payload(token, jwks, typ=TYP_REVOCATIONS, retired=frozenset(), what="the revocation list")
        revoked = {}
        for item in claims["revoked"]:
            revoked[str(item["jti"])] = dt.datetime.fromisoformat(item["revoked_at"]).astimezone(dt.UTC)
        return RevocationList(
            issuer=str(claims["iss"]),
            issued_at=_utc(claims["iat"], "the list's iat"),
            expires_at=_utc(claims["exp"], "the list's exp"),
            revoked=revoked,
            retired_kids=frozenset(str(k) for k in claims.get("retired_kids", [])),
        )
    except _InvalidError as exc:
        raise DomainError("revocations", exc.reason) from None
    except (KeyError, TypeError, ValueError) as exc:
        raise DomainError("revocations", f"malformed revocation list: {exc!r}") from None


def _canonical_hash(inputs: Mapping[str, Any]) -> str:
    return hashlib.sha256(canonical(inputs).encode("utf-8")).hexdigest()


def _same(name: str, claimed: Any, recomputed: Any) -> None:
    if isinstance(recomputed, bool):
        ok = claimed is recomputed
    elif isinstance(recomputed, int):
        ok = not isinstance(claimed, bool) and isinstance(claimed, int) and claimed == recomputed
    else:
        ok = isinstance(claimed, int | float) and not isinstance(claimed, bool) and float(claimed) == recomputed
    if not ok:
        raise _InvalidError(
            "radius", f"{name} = {claimed!r} does not recompute from the claimed inputs (gives {recomputed!r})"
        )


def _recompute(claims: Mapping[str, Any]) -> str:
    """Check the numbers against :mod:`utm.core`; a sentence saying what matched."""
    formula = claims.get("formula")
    if not isinstance(formula, Mapping):
        raise _InvalidError("formula", "no formula claim")
    name, version = formula.get("name"), formula.get("version")
    known = FORMULAS.get(name) if isinstance(name, str) else None
    if known is None:
        raise _InvalidError("formula", f"unknown formula {name!r}; this utm knows {', '.join(FORMULAS)}")
    if version != known.version:
        raise _InvalidError(
            "formula", f"formula {name} version {version!r} is unknown here (this utm: {known.version})"
        )
    inputs = claims.get("inputs")
    if not isinstance(inputs, Mapping):
        raise _InvalidError("radius", "no inputs claim")
    try:
        values = {f: inputs[f] for f in INPUT_FIELDS}
    except KeyError as exc:
        raise _InvalidError("radius", f"input {exc.args[0]} is missing") from None
    if any(isinstance(v, bool) or not isinstance(v, int | float) for v in values.values()):
        raise _InvalidError("radius", "every radius input must be a number")
    if _canonical_hash(inputs) != claims.get("inputs_hash"):
        raise _InvalidError("radius", "inputs_hash is not the SHA-256 of the claimed inputs")
    ri = RadiusInputs(**{f: float(v) for f, v in values.items()})
    try:
        if inputs.get("obstacle_kind") == "uav":
            v_o = float(filtered_rate_bound(inputs["obstacle_v_m"], inputs["obstacle_l"], ri.l))
            _same("inputs.v_o", values["v_o"], v_o)
        _same("v_o", claims.get("v_o"), float(ri.v_o))  # type: ignore[arg-type]
        held = claims.get("held_age")
        if known is FORMULA_1:
            if held is not None:
                raise _InvalidError("radius", "a formula 1 certificate has no held-age bound")
            res: Any = certify(ri)
        else:
            assert known is FORMULA_2
            if not isinstance(held, Mapping):
                raise _InvalidError("radius", "a formula 2 certificate needs its held_age claim")
            n_max = held.get("n_max")
            if isinstance(n_max, bool) or not isinstance(n_max, int) or inputs.get("n_max") != n_max:
                raise _InvalidError("radius", f"n_max {n_max!r} is not the n_max of the inputs")
            risk = held.get("risk_per_hour")
            if risk != inputs.get("risk_per_hour"):
                raise _InvalidError("radius", "risk_per_hour differs from the inputs'")
            theta, T_s = float(ri.theta_m), float(ri.T_s)  # type: ignore[arg-type]
            if risk is None:
                p = run_probability_bound(theta, packets_per_hour(T_s), n_max)
            else:
                derived, p = n_max_for_risk(theta, T_s, float(risk))
                _same("n_max (from risk_per_hour)", n_max, derived)
            _same("run_probability", held.get("run_probability"), p)
            res = certify_held_age(ri, n_max)
            _same("age_bound", held.get("age_bound"), float(res.age_bound))
    except DomainError as exc:
        raise _InvalidError("radius", f"the claimed inputs are outside the formula's domain: {exc}") from None
    for key in ("r_v", "r_e", "r_s", "r_s_plus_r_o"):
        _same(key, claims.get(key), float(getattr(res, key)))
    c3 = claims.get("condition_iii")
    if not isinstance(c3, Mapping):
        raise _InvalidError("radius", "no condition_iii claim")
    _same("condition_iii.holds", c3.get("holds"), bool(res.condition_iii))
    _same("condition_iii.speed_margin", c3.get("speed_margin"), float(res.speed_margin))
    return f"r_s = {float(res.r_s)!r} m recomputes from the inputs ({name} {version})"


def _window(claims: Mapping[str, Any], at: dt.datetime) -> str:
    nbf = _utc(claims.get("nbf"), "nbf")
    exp = _utc(claims.get("exp"), "exp")
    if at < nbf:
        raise _InvalidError("validity", f"not yet valid at {at.isoformat()}: valid from {nbf.isoformat()}")
    if at >= exp:
        raise _InvalidError("validity", f"expired at {exp.isoformat()} (checked at {at.isoformat()})")
    return f"{nbf.isoformat()} <= {at.isoformat()} < {exp.isoformat()}"


def _revocation(claims: Mapping[str, Any], rl: RevocationList | None, at: dt.datetime) -> str:
    if rl is None:
        return "not checked: no revocation list given"
    if rl.issuer != claims.get("iss"):
        raise _InvalidError(
            "revocation", f"the revocation list is from {rl.issuer!r}, the certificate from {claims.get('iss')!r}"
        )
    if at >= rl.expires_at:
        raise _InvalidError(
            "revocation",
            f"the revocation list expired at {rl.expires_at.isoformat()}: fetch a fresh one to check revocation",
        )
    revoked_at = rl.revoked.get(str(claims.get("jti")))
    if revoked_at is not None and revoked_at <= at:
        raise _InvalidError("revocation", f"revoked at {revoked_at.isoformat()}")
    return f"not revoked (list issued {rl.issued_at.isoformat()}, valid until {rl.expires_at.isoformat()})"


class _Steps:
    """The check running now, for the reason of a claim of the wrong shape."""

    def __init__(self) -> None:
        self.name = "header"


def check_claims(
    verdict: Verdict, step: _Steps, claims: Mapping[str, Any], at: dt.datetime, revocations: RevocationList | None
) -> None:
    """The checks every format ends with: the numbers recomputed, the validity window at ``at``, revocation."""
    step.name = "formula"
    verdict.passed("formula", _recompute(claims))
    step.name = "validity"
    verdict.passed("validity", _window(claims, at))
    step.name = "revocation"
    verdict.passed("revocation", _revocation(claims, revocations, at))


def checked(run: Callable[[Verdict, _Steps], None]) -> Verdict:
    """A verdict from ``run``, which records its checks; the first failure (or a malformed claim) is the reason."""
    verdict, step = Verdict(), _Steps()
    try:
        run(verdict, step)
    except _InvalidError as exc:
        verdict.checks.append(Check(exc.check, False, exc.reason))
        verdict.reason = exc.reason
        return verdict
    except DomainError as exc:  # the JWK Set itself is unusable
        verdict.checks.append(Check("key", False, exc.message))
        verdict.reason = exc.message
        return verdict
    except (TypeError, ValueError, KeyError, OverflowError, AttributeError) as exc:  # a claim of the wrong shape
        verdict.checks.append(Check(step.name, False, f"malformed claims: {exc!r}"))
        verdict.reason = f"malformed claims: {exc!r}"
        return verdict
    verdict.valid = True
    return verdict


def verify_certificate(
    token: str, jwks: Mapping[str, Any], *, at: dt.datetime, revocations: RevocationList | None = None
) -> Verdict:
    """Every check of the module docstring, at time ``at`` (aware); the first failure is the reason."""
    retired = revocations.retired_kids if revocations is not None else frozenset()

    def run(verdict: Verdict, step: _Steps) -> None:
        kid, claims = _signed_payload(token.strip(), jwks, typ=TYP_CERTIFICATE, retired=retired, what="the certificate")
        verdict.kid, verdict.claims = kid, claims
        verdict.passed("signature", f"ES256, key {kid}")
        check_claims(verdict, step, claims, at, revocations)

    return checked(run)
