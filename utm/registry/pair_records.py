"""One record per directed pair: the radius under a formula choice and the inputs snapshot a certificate stores.

Split from :mod:`utm.registry.certification` so that issuing and recomputing
share one conversion from core arrays to Python values, a slice at a time.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from utm.core import RadiusInputs
from utm.core.radius import pair_inputs
from utm.registry.radius_policy import FormulaChoice, PolicyRadii, policy_radii
from utm.registry.snapshot import FleetSnapshot
from utm.signing.claims import canonical

__all__ = ["RADIUS_INPUT_FIELDS", "PairRadius", "canonical_json", "inputs_hash", "pair_records"]

RADIUS_INPUT_FIELDS = ("r_m", "l", "v_m", "b", "v_b", "r_o", "v_o", "b_o", "v_bo", "T_s", "tau_dm", "theta_m")
"""Every field of :class:`utm.core.RadiusInputs`, in its order."""


canonical_json = canonical
"""Sorted keys, no spaces, no NaN: the text whose SHA-256 is a certificate's ``inputs_hash``."""


def inputs_hash(inputs: Mapping[str, Any]) -> str:
    """SHA-256 hex of :func:`canonical_json` of ``inputs``."""
    return hashlib.sha256(canonical_json(inputs).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class PairRadius:
    """The radius of one directed pair recomputed from registry data (m, m/s, s).

    ``inputs`` / ``inputs_hash`` are what a certificate issued now would
    store; for formula 2 ``inputs`` also holds ``n_max`` and ``risk_per_hour``
    (so the hash covers them).  ``n_max``, ``age_bound``, ``risk_per_hour``
    and ``run_probability`` are ``None`` for formula 1.
    """

    ownship_id: str
    obstacle_id: str
    r_v: float
    r_e: float
    r_s: float
    r_s_plus_r_o: float
    v_o: float
    condition_iii: bool
    speed_margin: float
    cooperative: bool
    inputs: dict[str, Any]
    inputs_hash: str
    inputs_json: str
    """:func:`canonical_json` of ``inputs`` (the text ``inputs_hash`` is the SHA-256 of)."""
    formula_name: str
    formula_version: str
    tau_dm_meaning: str
    n_max: int | None = None
    age_bound: float | None = None
    risk_per_hour: float | None = None
    run_probability: float | None = None


_SLICE = 50_000
"""Pairs converted to Python objects at a time (bounds memory for large fleets)."""


def pair_records(
    snap: FleetSnapshot, ownship: npt.NDArray[np.intp], obstacle: npt.NDArray[np.intp], choice: FormulaChoice
) -> tuple[Iterator[PairRadius], int]:
    """Radii of pairs ``ownship[k] <- obstacle[k]`` of ``snap`` under ``choice`` (one core call), and their count.

    The radii are computed now (domain errors raise here); the records are
    built lazily, :data:`_SLICE` pairs at a time.
    """
    inputs = pair_inputs(snap.fleet, ownship, obstacle)
    res = policy_radii(inputs, choice)
    n = int(ownship.shape[0])
    cooperative = np.asarray(snap.fleet.is_uav, dtype=bool)[obstacle]
    return _records(snap, ownship, obstacle, cooperative, inputs, res, n), n


def _records(
    snap: FleetSnapshot,
    ownship: npt.NDArray[np.intp],
    obstacle: npt.NDArray[np.intp],
    cooperative: npt.NDArray[np.bool_],
    inputs: RadiusInputs,
    res: PolicyRadii,
    n: int,
) -> Iterator[PairRadius]:
    info = res.choice.info
    held = res.choice.held_age
    full = {f: np.broadcast_to(np.asarray(getattr(inputs, f), dtype=np.float64), (n,)) for f in RADIUS_INPUT_FIELDS}
    names = ["r_v", "r_e", "r_s", "r_s_plus_r_o", "condition_iii", "speed_margin"]
    if held:
        names += ["n_max", "age_bound", "run_probability"]
    full_out = {k: np.broadcast_to(np.asarray(getattr(res, k)), (n,)) for k in names}
    risk = res.choice.risk_per_hour
    l_all = snap.fleet.l.tolist()
    v_m_all = snap.fleet.v_m.tolist()
    for start in range(0, n, _SLICE):
        sl = slice(start, start + _SLICE)
        cols = {f: a[sl].tolist() for f, a in full.items()}
        out = {k: a[sl].tolist() for k, a in full_out.items()}
        own = ownship[sl].tolist()
        obs = obstacle[sl].tolist()
        coop = cooperative[sl].tolist()
        for k in range(len(own)):
            i, j = own[k], obs[k]
            uav_obstacle = snap.kinds[j] == "uav"
            doc: dict[str, Any] = {f: cols[f][k] for f in RADIUS_INPUT_FIELDS}
            doc.update(
                ownship_version=snap.versions[i],
                obstacle_version=snap.versions[j],
                obstacle_kind=snap.kinds[j],
                obstacle_l=l_all[j] if uav_obstacle else None,
                obstacle_v_m=v_m_all[j] if uav_obstacle else None,
                link_id=snap.link_ids[j],
            )
            if held:
                doc.update(n_max=out["n_max"][k], risk_per_hour=risk)
            # only where they apply, so certificates on declared inputs keep the inputs (and hashes) they had
            prov = snap.provenance[j] if snap.provenance else {}
            if "uncertainty_policy" in prov:
                doc["uncertainty_policy"] = prov["uncertainty_policy"]
            if "provisional" in prov:
                doc["obstacle_provisional"] = prov["provisional"]
            text = canonical_json(doc)
            yield PairRadius(
                ownship_id=snap.ids[i],
                obstacle_id=snap.ids[j],
                r_v=out["r_v"][k],
                r_e=out["r_e"][k],
                r_s=out["r_s"][k],
                r_s_plus_r_o=out["r_s_plus_r_o"][k],
                v_o=doc["v_o"],
                condition_iii=bool(out["condition_iii"][k]),
                speed_margin=out["speed_margin"][k],
                cooperative=bool(coop[k]),
                inputs=doc,
                inputs_hash=hashlib.sha256(text.encode("utf-8")).hexdigest(),
                inputs_json=text,
                formula_name=info.name,
                formula_version=info.version,
                tau_dm_meaning=info.tau_dm_meaning,
                n_max=out["n_max"][k] if held else None,
                age_bound=out["age_bound"][k] if held else None,
                risk_per_hour=risk if held else None,
                run_probability=out["run_probability"][k] if held else None,
            )
