"""Certificate format 2: a batch of certificates under one signature (docs/certificates.md, "Format 2").

A fleet certification of ``n`` vehicles issues ``n (n - 1)`` certificates.
Format 1 signs each one; format 2 signs once per batch:

- every vehicle of the batch has a **vehicle document**: its id, kind,
  version, parameters and declared link, as the registry read them
  (:func:`vehicle_document`); a pair's inputs are those of its two vehicles
  (:func:`pair_inputs`), so they are stored and hashed once per vehicle, not
  once per pair;
- every certificate is a fixed 153-byte **leaf** (:data:`LEAF_DTYPE`): its
  id, the SHA-256 of its two vehicle documents, and its numbers as IEEE 754
  doubles, so a leaf holds the exact floats;
- the leaves of one ownship form a Merkle tree (RFC 9162, :mod:`utm.signing.merkle`),
  the ownships' roots a second one, and one JWS (``typ``
  ``utm-certificate-batch+jwt``) signs the batch's claims with the root of the second.

A certificate's document carries the batch JWS, its leaf's values, its two
vehicle documents and its two inclusion paths; :mod:`utm.signing.verify_batch`
checks it offline.  Pure: numpy and the standard library.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from utm.signing.claims import _iso, canonical, numeric_date

__all__ = [
    "BATCH_FORMAT",
    "LEAF_DTYPE",
    "LEAF_LAYOUT",
    "TYP_BATCH",
    "batch_claims",
    "document_hash",
    "leaf_records",
    "pair_inputs",
    "vehicle_document",
]

BATCH_FORMAT = 2
"""The ``format`` of a batch's claims and of a format 2 certificate document."""
TYP_BATCH = "utm-certificate-batch+jwt"
"""``typ`` header of a batch JWS."""
LEAF_LAYOUT = "utm-leaf-1"
"""Name of the leaf layout below, in the batch claims; a verifier refuses one it does not know."""

LEAF_DTYPE = np.dtype(
    [
        ("id", "S16"),  # the certificate id's 16 UUID bytes
        ("ownship", "S32"),  # SHA-256 of the ownship's vehicle document
        ("obstacle", "S32"),  # SHA-256 of the obstacle's vehicle document
        ("r_v", ">f8"),
        ("r_e", ">f8"),
        ("r_s", ">f8"),
        ("r_s_plus_r_o", ">f8"),
        ("v_o", ">f8"),
        ("speed_margin", ">f8"),
        ("age_bound", ">f8"),  # 0 under formula 1
        ("run_probability", ">f8"),  # 0 under formula 1
        ("n_max", ">i8"),  # -1 under formula 1
        ("flags", "u1"),  # bit 0: condition (iii) holds; bit 1: the obstacle is cooperative
    ]
)
"""One leaf: 153 bytes, big-endian, no padding."""

_OWNSHIP_FIELDS = ("r_m", "l", "v_m", "b", "v_b")
_LINK_FIELDS = ("T_s", "tau_dm", "theta_m", "b_o", "v_bo")


def document_hash(doc: Mapping[str, Any]) -> bytes:
    """SHA-256 of the canonical JSON of a vehicle document."""
    return hashlib.sha256(canonical(doc).encode("utf-8")).digest()


def vehicle_document(
    *,
    vehicle_id: str,
    kind: str,
    version: int,
    radius: float,
    l: float | None,
    v_m: float | None,
    b: float | None,
    v_b: float | None,
    v_o: float | None,
    link_id: int | None,
    link: Mapping[str, float] | None,
    provenance: Mapping[str, str],
) -> dict[str, Any]:
    """What a batch records of one vehicle: ``r_m l v_m b v_b`` of a UAV or ``r_o v_o`` of another kind, its link."""
    doc: dict[str, Any] = {"id": vehicle_id, "kind": kind, "version": version, "link_id": link_id}
    if kind == "uav":
        doc.update(r_m=radius, l=l, v_m=v_m, b=b, v_b=v_b)
    else:
        doc.update(r_o=radius, v_o=v_o)
    if link is not None:
        doc.update({f: link[f] for f in _LINK_FIELDS})
    for key in ("uncertainty_policy", "provisional"):
        if key in provenance:
            doc[key] = provenance[key]
    return doc


def pair_inputs(
    own: Mapping[str, Any], obs: Mapping[str, Any], *, v_o: float, n_max: int | None, risk_per_hour: float | None
) -> dict[str, Any]:
    """The inputs snapshot of ``own <- obs``: key for key what a format 1 certificate stores as ``inputs``.

    ``v_o`` is the pair's (a UAV obstacle's depends on both vehicles' ``l``);
    ``n_max`` and ``risk_per_hour`` are given under formula 2 only.
    """
    uav = obs["kind"] == "uav"
    doc: dict[str, Any] = {f: own[f] for f in _OWNSHIP_FIELDS}
    doc.update({f: obs[f] for f in _LINK_FIELDS})
    doc.update(
        r_o=obs["r_m"] if uav else obs["r_o"],
        v_o=v_o,
        ownship_version=own["version"],
        obstacle_version=obs["version"],
        obstacle_kind=obs["kind"],
        obstacle_l=obs["l"] if uav else None,
        obstacle_v_m=obs["v_m"] if uav else None,
        link_id=obs["link_id"],
    )
    if n_max is not None:
        doc.update(n_max=n_max, risk_per_hour=risk_per_hour)
    if "uncertainty_policy" in obs:
        doc["uncertainty_policy"] = obs["uncertainty_policy"]
    if "provisional" in obs:
        doc["obstacle_provisional"] = obs["provisional"]
    return doc


def leaf_records(
    *,
    ids: npt.ArrayLike,
    ownship: npt.ArrayLike,
    obstacle: npt.ArrayLike,
    r_v: npt.ArrayLike,
    r_e: npt.ArrayLike,
    r_s: npt.ArrayLike,
    r_s_plus_r_o: npt.ArrayLike,
    v_o: npt.ArrayLike,
    speed_margin: npt.ArrayLike,
    condition_iii: npt.ArrayLike,
    cooperative: npt.ArrayLike,
    age_bound: npt.ArrayLike | None = None,
    run_probability: npt.ArrayLike | None = None,
    n_max: npt.ArrayLike | None = None,
) -> bytes:
    """The leaves of ``n`` certificates, ``n * LEAF_DTYPE.itemsize`` bytes (all arguments of length ``n``).

    ``ids`` are 16-byte UUIDs, ``ownship``/``obstacle`` 32-byte document
    hashes; the held-age fields are ``None`` under formula 1.  Vectorised: the
    registry builds a million leaves at once, a verifier one.
    """
    flags = np.asarray(condition_iii, dtype=bool).astype(np.uint8) | (np.asarray(cooperative, dtype=bool) << 1)
    out = np.zeros(flags.shape[0], dtype=LEAF_DTYPE)
    out["id"], out["ownship"], out["obstacle"] = ids, ownship, obstacle
    for name, values in (
        ("r_v", r_v),
        ("r_e", r_e),
        ("r_s", r_s),
        ("r_s_plus_r_o", r_s_plus_r_o),
        ("v_o", v_o),
        ("speed_margin", speed_margin),
    ):
        out[name] = values
    if n_max is None:
        out["n_max"] = -1
    else:
        out["age_bound"], out["run_probability"], out["n_max"] = age_bound, run_probability, n_max
    out["flags"] = flags
    return out.tobytes()


def batch_claims(
    *,
    issuer: str,
    batch_id: str,
    phase: str,
    formula_name: str,
    formula_version: str,
    tau_dm_meaning: str | None,
    risk_per_hour: float | None,
    issued_at: dt.datetime,
    expires_at: dt.datetime,
    issued_by: str,
    certificates: int,
    ownships: int,
    root: bytes,
) -> dict[str, Any]:
    """The claims a batch JWS signs; ``root`` is the root of the tree over the ownships' roots."""
    return {
        "iss": issuer,
        "jti": batch_id,
        "iat": numeric_date(issued_at),
        "nbf": numeric_date(issued_at),
        "exp": numeric_date(expires_at),
        "format": BATCH_FORMAT,
        "phase": phase,
        "formula": {"name": formula_name, "version": formula_version, "tau_dm_meaning": tau_dm_meaning},
        "risk_per_hour": risk_per_hour,
        "issued_at": _iso(issued_at),
        "expires_at": _iso(expires_at),
        "issued_by": issued_by,
        "certificates": certificates,
        "ownships": ownships,
        "leaf": LEAF_LAYOUT,
        "root": root.hex(),
    }
