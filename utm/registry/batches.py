"""Fleet certification as one batch (certificate format 2, :mod:`utm.signing.batch`): compact rows, one signature.

:func:`write_batch` stores a fleet's certificates with no inputs of their own
(the batch row holds each vehicle's document once), builds every leaf and the
Merkle trees with numpy and :mod:`hashlib` over the core's arrays, signs the
root once, and streams the rows with :func:`utm.registry._bulk.insert_certificates`.
:func:`certificate_document` gives one certificate of a batch as the document a
verifier checks offline (:mod:`utm.signing.verify_batch`).  Repositories never commit.
"""

from __future__ import annotations

import datetime as dt
import itertools
import os
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt
from sqlalchemy import select
from sqlalchemy.orm import Session

from utm.registry._bulk import COLUMNS, Progress, Same, insert_columns
from utm.registry.models import Certificate, CertificateBatch
from utm.registry.radius_policy import PolicyRadii
from utm.registry.snapshot import FleetSnapshot
from utm.signing import merkle
from utm.signing.batch import (
    BATCH_FORMAT,
    LEAF_DTYPE,
    TYP_BATCH,
    batch_claims,
    document_hash,
    leaf_records,
    vehicle_document,
)
from utm.signing.claims import encode_claims
from utm.signing.jws import Signer

__all__ = ["BATCH_COLUMNS", "certificate_document", "vehicle_documents", "write_batch"]

BATCH_COLUMNS = (
    *(c for c in COLUMNS if c not in ("inputs", "inputs_hash", "tau_dm_meaning", "jws", "signing_kid")),
    "batch_id",
    "leaf",
)
"""A batch's row has no ``inputs``, ``inputs_hash``, ``tau_dm_meaning``, ``jws``, ``signing_kid``: its batch does."""


def vehicle_documents(snap: FleetSnapshot) -> list[dict[str, Any]]:
    """Each vehicle's document, in the snapshot's order, with the floats the core read."""
    f = snap.fleet
    cols = {k: np.asarray(getattr(f, k), dtype=np.float64).tolist() for k in ("radius", "l", "v_m", "b", "v_b", "v_o")}
    links = {
        k: np.asarray(getattr(f, k), dtype=np.float64).tolist() for k in ("T_s", "tau_dm", "theta_m", "b_o", "v_bo")
    }
    out = []
    for k, vid in enumerate(snap.ids):
        has_link = snap.link_ids[k] is not None
        out.append(
            vehicle_document(
                vehicle_id=vid,
                kind=snap.kinds[k],
                version=snap.versions[k],
                radius=cols["radius"][k],
                l=cols["l"][k],
                v_m=cols["v_m"][k],
                b=cols["b"][k],
                v_b=cols["v_b"][k],
                v_o=cols["v_o"][k],
                link_id=snap.link_ids[k],
                link={name: v[k] for name, v in links.items()} if has_link else None,
                provenance=snap.provenance[k] if snap.provenance else {},
            )
        )
    return out


def _uuids(n: int) -> npt.NDArray[np.bytes_]:
    """``n`` random (version 4) UUIDs in ascending order, as an ``S16`` array of their bytes.

    Ascending, so that the rows (in pair order) reach the primary key's index in its order, not at random
    places.  Each id is as random as any UUID 4.
    """
    raw = np.frombuffer(os.urandom(16 * n), dtype=np.uint8).reshape(n, 16).copy()
    raw[:, 6] = (raw[:, 6] & 0x0F) | 0x40
    raw[:, 8] = (raw[:, 8] & 0x3F) | 0x80
    words = raw.view(">u8")
    raw = raw[np.lexsort((words[:, 1], words[:, 0]))]
    return raw.view("S16").reshape(n)


def _uuid_text(ids: npt.NDArray[np.bytes_]) -> list[str]:
    """The text form of UUIDs given as an ``S16`` array."""
    h = ids.tobytes().hex()
    return [
        f"{h[s : s + 8]}-{h[s + 8 : s + 12]}-{h[s + 12 : s + 16]}-{h[s + 16 : s + 20]}-{h[s + 20 : s + 32]}"
        for s in range(0, len(h), 32)
    ]


def write_batch(
    session: Session,
    *,
    snap: FleetSnapshot,
    ownship: npt.NDArray[np.intp],
    obstacle: npt.NDArray[np.intp],
    res: PolicyRadii,
    v_o: npt.NDArray[np.float64],
    phase: str,
    issued_by: str,
    issued_at: dt.datetime,
    expires_at: dt.datetime,
    signer: Signer | None,
    chunk_size: int,
    progress: Progress | None,
) -> str:
    """Store the pairs ``ownship[k] <- obstacle[k]`` (ordered by ownship) as one batch; its id.

    ``res`` are the core's radii of those pairs and ``v_o`` their obstacle rates.  The batch row is
    flushed first (the certificates refer to it); the rows then stream in ``chunk_size`` chunks, each
    chunk's leaves hashed as it goes, so memory holds one chunk of rows and leaves, not the fleet's; the
    root is signed and the batch row completed once the last one is in (one transaction: all or nothing).
    """
    n = int(ownship.shape[0])
    held = res.choice.held_age
    info = res.choice.info
    risk = res.choice.risk_per_hour if held else None
    docs = vehicle_documents(snap)
    doc_hashes = np.array([document_hash(d) for d in docs], dtype="S32")
    id_bytes = _uuids(n)

    def col(name: str, dtype: Any = np.float64) -> npt.NDArray[Any]:
        return np.broadcast_to(np.asarray(getattr(res, name), dtype=dtype), (n,))

    cooperative = np.asarray(snap.fleet.is_uav, dtype=bool)[obstacle]
    nums = {k: col(k) for k in ("r_v", "r_e", "r_s", "r_s_plus_r_o", "speed_margin")}
    c3 = col("condition_iii", bool)
    extra = {k: col(k) for k in ("age_bound", "run_probability")} if held else {}
    n_max = col("n_max", np.int64) if held else None
    batch = CertificateBatch(
        id=str(uuid.uuid4()),
        issued_at=issued_at,
        expires_at=expires_at,
        issued_by=issued_by,
        certificates=n,
        tau_dm_meaning=info.tau_dm_meaning,
        vehicles=docs,
        ownship_roots="",  # completed below, once every leaf is known
        root="",
    )
    session.add(batch)
    session.flush()
    groups = _Groups()
    ids_of = snap.ids

    def chunks() -> Iterator[list[Any]]:
        for start in range(0, n, chunk_size):
            sl = slice(start, min(n, start + chunk_size))
            own = ownship[sl]
            records = leaf_records(
                ids=id_bytes[sl],
                ownship=doc_hashes[own],
                obstacle=doc_hashes[obstacle[sl]],
                v_o=v_o[sl],
                condition_iii=c3[sl],
                cooperative=cooperative[sl],
                n_max=None if n_max is None else n_max[sl],
                **{k: v[sl] for k, v in nums.items()},
                **{k: v[sl] for k, v in extra.items()},
            )
            positions = groups.add(own, merkle.leaf_hashes(records, LEAF_DTYPE.itemsize))
            yield [
                _uuid_text(id_bytes[sl]),
                [ids_of[i] for i in own.tolist()],
                [ids_of[j] for j in obstacle[sl].tolist()],
                Same(phase),
                *(nums[k][sl].tolist() for k in ("r_v", "r_e", "r_s", "r_s_plus_r_o")),
                v_o[sl].tolist(),
                c3[sl].tolist(),
                nums["speed_margin"][sl].tolist(),
                cooperative[sl].tolist(),
                Same(info.name),
                Same(info.version),
                Same(None) if n_max is None else n_max[sl].tolist(),
                extra["age_bound"][sl].tolist() if held else Same(None),
                Same(risk),
                extra["run_probability"][sl].tolist() if held else Same(None),
                Same(issued_at),
                Same(expires_at),
                Same(issued_by),
                Same("valid"),
                Same(batch.id),
                positions,
            ]

    insert_columns(session.connection(), BATCH_COLUMNS, chunks(), progress=progress)
    roots = groups.roots()
    root = merkle.levels(roots)[-1][0]
    batch.ownship_roots, batch.root = "".join(r.hex() for r in roots), root.hex()
    if signer is not None:
        claims = batch_claims(
            issuer=signer.issuer,
            batch_id=batch.id,
            phase=phase,
            formula_name=info.name,
            formula_version=info.version,
            tau_dm_meaning=info.tau_dm_meaning,
            risk_per_hour=risk,
            issued_at=issued_at,
            expires_at=expires_at,
            issued_by=issued_by,
            certificates=n,
            ownships=len(roots),
            root=root,
        )
        batch.jws, batch.signing_kid = signer.sign_payload(encode_claims(claims), typ=TYP_BATCH), signer.kid
    session.flush()
    return batch.id


class _Groups:
    """The leaves of the ownship being written (pairs come ownship by ownship) and the roots of those done."""

    def __init__(self) -> None:
        self._roots: list[bytes] = []
        self._pending: list[bytes] = []
        self._ownship: int | None = None

    def add(self, ownship: npt.NDArray[np.intp], leaves: list[bytes]) -> list[int]:
        """Take the next leaves (of pairs of these ownships); each one's position in its ownship's tree."""
        m = len(leaves)
        cuts = [0, *(np.flatnonzero(ownship[1:] != ownship[:-1]) + 1).tolist(), m]
        positions: list[int] = []
        for a, b in itertools.pairwise(cuts):
            if a == b:
                continue
            g = int(ownship[a])
            if g != self._ownship:
                self._close()
                self._ownship = g
            positions.extend(range(len(self._pending), len(self._pending) + b - a))
            self._pending.extend(leaves[a:b])
        return positions

    def _close(self) -> None:
        if self._pending:
            self._roots.append(merkle.levels(self._pending)[-1][0])
        self._pending = []

    def roots(self) -> list[bytes]:
        """Every ownship's root, in order (closes the last one)."""
        self._close()
        return self._roots


_LEAF_COLUMNS = (
    Certificate.id,
    Certificate.obstacle_id,
    Certificate.r_v,
    Certificate.r_e,
    Certificate.r_s,
    Certificate.r_s_plus_r_o,
    Certificate.v_o,
    Certificate.speed_margin,
    Certificate.condition_iii,
    Certificate.cooperative,
    Certificate.age_bound,
    Certificate.run_probability,
    Certificate.n_max,
)


def certificate_document(session: Session, cert: Certificate) -> dict[str, Any]:
    """Certificate ``cert`` of a batch as a format 2 document, with its two inclusion paths.

    The ownship's leaves are rebuilt from its rows of the batch (hundreds, one indexed query); the
    ownships' roots are stored with the batch.
    """
    b = cert.batch
    if b is None:
        raise ValueError(f"certificate {cert.id} was not issued in a batch")
    owners = [d["id"] for d in b.vehicles if d["kind"] == "uav"]
    i = owners.index(cert.ownship_id)
    rows = session.execute(
        select(*_LEAF_COLUMNS)
        .where(Certificate.batch_id == b.id, Certificate.ownship_id == cert.ownship_id)
        .order_by(Certificate.leaf)
    ).all()
    held = cert.n_max is not None
    cols = list(zip(*rows, strict=True))
    own_hash = document_hash(b.vehicle(cert.ownship_id))
    records = leaf_records(
        ids=[uuid.UUID(x).bytes for x in cols[0]],
        ownship=[own_hash] * len(rows),
        obstacle=[document_hash(b.vehicle(x)) for x in cols[1]],
        r_v=cols[2],
        r_e=cols[3],
        r_s=cols[4],
        r_s_plus_r_o=cols[5],
        v_o=cols[6],
        speed_margin=cols[7],
        condition_iii=cols[8],
        cooperative=cols[9],
        **({"age_bound": cols[10], "run_probability": cols[11], "n_max": cols[12]} if held else {}),
    )
    leaves = merkle.leaf_hashes(records, LEAF_DTYPE.itemsize)
    roots = [bytes.fromhex(b.ownship_roots[k : k + 64]) for k in range(0, len(b.ownship_roots), 64)]
    assert cert.leaf is not None
    return {
        "format": BATCH_FORMAT,
        "batch": b.jws,
        "id": cert.id,
        "ownship": b.vehicle(cert.ownship_id),
        "obstacle": b.vehicle(cert.obstacle_id),
        "r_v": cert.r_v,
        "r_e": cert.r_e,
        "r_s": cert.r_s,
        "r_s_plus_r_o": cert.r_s_plus_r_o,
        "v_o": cert.v_o,
        "condition_iii": {"holds": cert.condition_iii, "speed_margin": cert.speed_margin},
        "cooperative": cert.cooperative,
        "held_age": (
            {
                "n_max": cert.n_max,
                "age_bound": cert.age_bound,
                "risk_per_hour": cert.risk_per_hour,
                "run_probability": cert.run_probability,
            }
            if held
            else None
        ),
        "ownship_index": i,
        "leaf_index": cert.leaf,
        "leaves": len(leaves),
        "path": [h.hex() for h in merkle.inclusion_proof(merkle.levels(leaves), cert.leaf)],
        "ownship_path": [h.hex() for h in merkle.inclusion_proof(merkle.levels(roots), i)],
    }
