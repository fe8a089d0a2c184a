"""Offline verification of a format 2 certificate document (:mod:`utm.signing.batch`).

The checks of :mod:`utm.signing.verify`, with the inclusion proof in place of
a signature per certificate:

1. the batch JWS: header (``typ`` ``utm-certificate-batch+jwt``), key and
   signature, claims ``format`` 2 and leaf layout ``utm-leaf-1``;
2. the inclusion: the certificate's leaf, rebuilt from the document's values
   and the SHA-256 of its two vehicle documents, leads by its path to its
   ownship's root, and that root by the second path to the signed root;
3. the numbers: the pair's inputs are put together from the two vehicle
   documents, and everything is recomputed with :mod:`utm.core` exactly as
   for format 1 (bit for bit);
4. the validity window and revocation, by the certificate's own id.

:func:`verify_document` takes either format: a compact JWS (format 1) or a
format 2 document as JSON text.
"""

from __future__ import annotations

import datetime as dt
import json
import uuid
from collections.abc import Mapping
from typing import Any

from utm.signing import merkle
from utm.signing.batch import BATCH_FORMAT, LEAF_DTYPE, LEAF_LAYOUT, TYP_BATCH, document_hash, leaf_records, pair_inputs
from utm.signing.verify import (
    RevocationList,
    Verdict,
    _canonical_hash,
    _InvalidError,
    _same,
    _signed_payload,
    _Steps,
    check_claims,
    checked,
    verify_certificate,
)

__all__ = ["is_batch_document", "verify_batch_certificate", "verify_document"]


def is_batch_document(text: str) -> bool:
    """Whether ``text`` is JSON of a format 2 certificate document (else: a format 1 JWS or its JSON)."""
    try:
        doc = json.loads(text)
    except ValueError:
        return False
    return isinstance(doc, dict) and doc.get("format") == BATCH_FORMAT and "batch" in doc


def _hashes(value: Any, what: str) -> list[bytes]:
    if not isinstance(value, list) or not all(isinstance(h, str) and len(h) == 64 for h in value):
        raise _InvalidError("inclusion", f"{what} is not a list of SHA-256 hex digests")
    return [bytes.fromhex(h) for h in value]


def _index(doc: Mapping[str, Any], name: str) -> int:
    v = doc.get(name)
    if isinstance(v, bool) or not isinstance(v, int):
        raise _InvalidError("inclusion", f"{name} is not an integer: {v!r}")
    return v


def _leaf(doc: Mapping[str, Any], own: Mapping[str, Any], obs: Mapping[str, Any], held: Any) -> bytes:
    c3 = doc["condition_iii"]
    extra: dict[str, Any] = {}
    if held is not None:
        extra = {
            "age_bound": [held["age_bound"]],
            "run_probability": [held["run_probability"]],
            "n_max": [held["n_max"]],
        }
    return leaf_records(
        ids=[uuid.UUID(doc["id"]).bytes],
        ownship=[document_hash(own)],
        obstacle=[document_hash(obs)],
        **{k: [float(doc[k])] for k in ("r_v", "r_e", "r_s", "r_s_plus_r_o", "v_o")},
        speed_margin=[float(c3["speed_margin"])],
        condition_iii=[c3["holds"] is True],
        cooperative=[doc["cooperative"] is True],
        **extra,
    )


def _included(doc: Mapping[str, Any], batch: Mapping[str, Any], leaf: bytes) -> str:
    if batch.get("leaf") != LEAF_LAYOUT:
        raise _InvalidError("inclusion", f"leaf layout {batch.get('leaf')!r}, this utm reads {LEAF_LAYOUT}")
    assert len(leaf) == LEAF_DTYPE.itemsize
    (h,) = merkle.leaf_hashes(leaf, LEAF_DTYPE.itemsize)
    k, m = _index(doc, "leaf_index"), _index(doc, "leaves")
    i, n = _index(doc, "ownship_index"), _index(batch, "ownships")
    group = merkle.root_from_proof(h, k, m, _hashes(doc.get("path"), "path"))
    top = (
        None if group is None else merkle.root_from_proof(group, i, n, _hashes(doc.get("ownship_path"), "ownship_path"))
    )
    if top is None or top.hex() != batch.get("root"):
        raise _InvalidError(
            "inclusion", "the certificate is not in the signed batch (its leaf and paths give another root)"
        )
    return f"leaf {k} of {m} under ownship {i} of {n}, root {top.hex()[:16]}..."


def _claims(
    doc: Mapping[str, Any], batch: Mapping[str, Any], own: Mapping[str, Any], obs: Mapping[str, Any]
) -> dict[str, Any]:
    """The document as format 1 claims: what :func:`utm.signing.verify._recompute` checks and a verdict shows."""
    held = doc.get("held_age")
    inputs = pair_inputs(
        own,
        obs,
        v_o=doc["v_o"],
        n_max=held["n_max"] if isinstance(held, Mapping) else None,
        risk_per_hour=held["risk_per_hour"] if isinstance(held, Mapping) else None,
    )
    return {
        "iss": batch.get("iss"),
        "sub": f"{own['id']}<-{obs['id']}",
        "jti": doc["id"],
        "batch": batch.get("jti"),
        **{k: batch.get(k) for k in ("iat", "nbf", "exp", "phase", "formula", "issued_at", "expires_at", "issued_by")},
        "format": BATCH_FORMAT,
        "ownship_id": own["id"],
        "obstacle_id": obs["id"],
        "inputs": inputs,
        "inputs_hash": _canonical_hash(inputs),
        **{k: doc.get(k) for k in ("r_v", "r_e", "r_s", "r_s_plus_r_o", "v_o", "condition_iii", "cooperative")},
        "held_age": held,
    }


def _consistent(
    claims: Mapping[str, Any], batch: Mapping[str, Any], own: Mapping[str, Any], obs: Mapping[str, Any]
) -> None:
    if own.get("kind") != "uav":
        raise _InvalidError("radius", "the ownship's vehicle document is not a uav")
    if own.get("id") == obs.get("id"):
        raise _InvalidError("radius", "a vehicle is not its own obstacle")
    _same("cooperative", claims["cooperative"], obs.get("kind") == "uav")
    if obs.get("kind") != "uav":
        _same("v_o (the obstacle's declared)", claims["v_o"], float(obs["v_o"]))
    held = claims["held_age"]
    if isinstance(held, Mapping) and held.get("risk_per_hour") != batch.get("risk_per_hour"):
        raise _InvalidError("radius", "risk_per_hour differs from the batch's")


def verify_batch_certificate(
    doc: Mapping[str, Any], jwks: Mapping[str, Any], *, at: dt.datetime, revocations: RevocationList | None = None
) -> Verdict:
    """Every check of the module docstring on a format 2 document at ``at`` (aware); the first failure is the reason."""
    retired = revocations.retired_kids if revocations is not None else frozenset()

    def run(verdict: Verdict, step: _Steps) -> None:
        token = doc.get("batch")
        if not isinstance(token, str):
            raise _InvalidError("header", "the document has no batch JWS")
        kid, batch = _signed_payload(
            token.strip(), jwks, typ=TYP_BATCH, retired=retired, what="the certificate's batch", fmt=BATCH_FORMAT
        )
        verdict.kid = kid
        verdict.passed("signature", f"ES256, key {kid}, batch {batch.get('jti')}")
        step.name = "inclusion"
        own, obs = doc["ownship"], doc["obstacle"]
        if not isinstance(own, Mapping) or not isinstance(obs, Mapping):
            raise _InvalidError("inclusion", "the vehicle documents are missing")
        verdict.passed("inclusion", _included(doc, batch, _leaf(doc, own, obs, doc.get("held_age"))))
        step.name = "formula"
        claims = _claims(doc, batch, own, obs)
        verdict.claims = claims
        _consistent(claims, batch, own, obs)
        check_claims(verdict, step, claims, at, revocations)

    return checked(run)


def verify_document(
    text: str, jwks: Mapping[str, Any], *, at: dt.datetime, revocations: RevocationList | None = None
) -> Verdict:
    """A format 1 compact JWS or a format 2 document (JSON), whichever ``text`` is."""
    if is_batch_document(text):
        return verify_batch_certificate(json.loads(text), jwks, at=at, revocations=revocations)
    return verify_certificate(text, jwks, at=at, revocations=revocations)
