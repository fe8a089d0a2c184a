"""The claims of a certificate JWS and of the signed revocation list (docs/certificates.md has the tables).

A certificate's claims are everything needed to check it without the
service: the directed pair, the formula's name and version, every input the
radius was computed from (the registry's ``inputs`` snapshot, whose SHA-256
is ``inputs_hash``), the radius and its parts, the formula 2 loss-run bound,
and the validity window.  ``iat``/``nbf``/``exp`` are whole seconds (RFC 7519
NumericDate) rounded *down*, so the JWS never outlives the registry's row;
``issued_at``/``expires_at`` keep the exact times.
"""

from __future__ import annotations

import datetime as dt
import functools
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["CLAIMS_FORMAT", "canonical", "certificate_claims", "encode_claims", "numeric_date", "revocation_claims"]

CLAIMS_FORMAT = 1
"""Version of the claim layout (``format``); a verifier refuses layouts it does not know."""


def canonical(doc: Mapping[str, Any]) -> str:
    """Sorted keys, no spaces, no NaN: the text whose SHA-256 is an ``inputs_hash`` (or a vehicle document's)."""
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)


@functools.lru_cache(maxsize=64)
def numeric_date(t: dt.datetime) -> int:
    """Seconds since the epoch, rounded down (RFC 7519 NumericDate)."""
    return math.floor(t.timestamp())


@functools.lru_cache(maxsize=64)
def _iso(t: dt.datetime) -> str:
    # a fleet's million certificates share two times: format them once
    return t.isoformat()


def encode_claims(claims: Mapping[str, Any], *, inputs_json: str | None = None) -> bytes:
    """The JSON payload of ``claims`` (compact, no NaN).

    ``inputs_json`` is the canonical JSON text of ``claims["inputs"]`` when the
    caller already has it (the registry does: its SHA-256 is ``inputs_hash``);
    it is spliced in instead of encoding the inputs again, which is most of
    the payload.  The bytes differ from a plain ``json.dumps`` only in key order.
    """
    if inputs_json is None:
        return json.dumps(claims, separators=(",", ":"), allow_nan=False, ensure_ascii=False).encode()
    rest = {k: v for k, v in claims.items() if k != "inputs"}
    head = json.dumps(rest, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    return f'{head[:-1]},"inputs":{inputs_json}}}'.encode()


def certificate_claims(
    *,
    issuer: str,
    cert_id: str,
    ownship_id: str,
    obstacle_id: str,
    phase: str,
    formula_name: str,
    formula_version: str,
    tau_dm_meaning: str | None,
    inputs: Mapping[str, Any],
    inputs_hash: str,
    r_v: float,
    r_e: float,
    r_s: float,
    r_s_plus_r_o: float,
    v_o: float,
    condition_iii: bool,
    speed_margin: float,
    cooperative: bool,
    n_max: int | None,
    age_bound: float | None,
    risk_per_hour: float | None,
    run_probability: float | None,
    issued_at: dt.datetime,
    expires_at: dt.datetime,
    issued_by: str,
) -> dict[str, Any]:
    """The claims of one certificate, as signed."""
    held_age = (
        None
        if n_max is None
        else {
            "n_max": n_max,
            "age_bound": age_bound,
            "risk_per_hour": risk_per_hour,
            "run_probability": run_probability,
        }
    )
    return {
        "iss": issuer,
        "sub": f"{ownship_id}<-{obstacle_id}",
        "jti": cert_id,
        "iat": numeric_date(issued_at),
        "nbf": numeric_date(issued_at),
        "exp": numeric_date(expires_at),
        "format": CLAIMS_FORMAT,
        "ownship_id": ownship_id,
        "obstacle_id": obstacle_id,
        "phase": phase,
        "formula": {"name": formula_name, "version": formula_version, "tau_dm_meaning": tau_dm_meaning},
        "inputs": inputs,
        "inputs_hash": inputs_hash,
        "r_v": r_v,
        "r_e": r_e,
        "r_s": r_s,
        "r_s_plus_r_o": r_s_plus_r_o,
        "v_o": v_o,
        "condition_iii": {"holds": condition_iii, "speed_margin": speed_margin},
        "cooperative": cooperative,
        "held_age": held_age,
        "issued_at": _iso(issued_at),
        "expires_at": _iso(expires_at),
        "issued_by": issued_by,
    }


def revocation_claims(
    *,
    issuer: str,
    now: dt.datetime,
    ttl: dt.timedelta,
    revoked: Sequence[tuple[str, dt.datetime, dt.datetime]],
    retired_kids: Sequence[str],
) -> dict[str, Any]:
    """The claims of the revocation list: ``revoked`` is ``(certificate id, revoked_at, expires_at)``."""
    return {
        "iss": issuer,
        "iat": numeric_date(now),
        "nbf": numeric_date(now),
        "exp": numeric_date(now + ttl),
        "format": CLAIMS_FORMAT,
        "revoked": [
            {"jti": cid, "revoked_at": revoked_at.isoformat(), "expires_at": expires_at.isoformat()}
            for cid, revoked_at, expires_at in revoked
        ],
        "retired_kids": list(retired_kids),
    }
