"""What the monitor knows from the registry, as plain records and as arrays aligned with the tracks.

The service layer converts registry rows into :class:`RegistrySnapshot`
(vehicles and certificates); the engine compiles it into per-track arrays
(:class:`ParamTable`) and a sorted certificate index (:class:`CertIndex`)
so that every lookup over candidate pairs is vectorised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
import numpy.typing as npt

from utm.core import FORMULA_NAME, Fleet, filtered_rate_bound, separation_core
from utm.monitor.tracks import TrackTable

__all__ = ["CertIndex", "CertificateRecord", "ParamTable", "RegistrySnapshot", "VehicleParams", "pair_key"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_PARAMS = ("radius", "l", "v_m", "b", "v_b", "v_o", "T_s", "tau_dm", "theta_m", "b_o", "v_bo")
# Harmless in-domain values for missing parameters: such vehicles are marked
# incomplete and never judged, but the Fleet arrays must stay finite.
_FILL = {"l": 1.0, "T_s": 1.0}


@dataclass(frozen=True)
class VehicleParams:
    """A registered vehicle's parameters (SI) and its declared link as a broadcaster; ``None`` = not declared.

    For a UAV ``radius`` is ``r_m``; for a non-cooperative obstacle it is
    ``r_o`` and ``v_o`` is its declared bound on ``||xi_o'||``.

    ``operator_id`` is the operator the registry says the vehicle belongs to:
    the monitor accepts its states only on that operator's keys
    (``utm/v2/<airspace>/state/<operator>/<vehicle_id>``).  ``None`` only in
    snapshots that predate the operator (recordings made before key space
    ``v2``, hand-built test snapshots): the first operator whose key
    carries the vehicle then claims it, as for an unregistered vehicle.
    """

    vehicle_id: str
    is_uav: bool
    radius: float | None = None
    l: float | None = None
    v_m: float | None = None
    b: float | None = None
    v_b: float | None = None
    v_o: float | None = None
    T_s: float | None = None
    tau_dm: float | None = None
    theta_m: float | None = None
    b_o: float | None = None
    v_bo: float | None = None
    operator_id: str | None = None

    @property
    def complete(self) -> bool:
        """Every parameter the radius needs for this kind of vehicle is present and in its domain.

        Domain as in :mod:`utm.core.radius`: bounds ``>= 0``, ``l > 0``,
        ``T_s > 0``, ``0 <= theta_m < 1``, all finite.
        """
        need = ["radius", "T_s", "tau_dm", "theta_m", "b_o", "v_bo"]
        need += ["l", "v_m", "b", "v_b"] if self.is_uav else ["v_o"]
        values = {name: getattr(self, name) for name in need}
        if not all(_finite(v) and v >= 0 for v in values.values()):
            return False
        if self.is_uav and not values["l"] > 0:
            return False
        return bool(values["T_s"] > 0 and values["theta_m"] < 1)


def _finite(value: float | None) -> bool:
    return value is not None and math.isfinite(value)


@dataclass(frozen=True)
class CertificateRecord:
    """A certificate of directed pair ``ownship <- obstacle``: its radius and the link assumptions it relies on.

    ``valid_until_ns = None`` means no expiry.  The link assumptions
    (``T_s``, ``tau_dm``, ``theta_m``) are those of the obstacle's broadcast
    as written in the certificate's inputs snapshot; ``tau_dm`` bounds the
    transport delay (receive minus send time) of every packet that counts as
    received (:data:`utm.core.TAU_DM_MEANING`).

    Inputs of Theorem A' (``docs/formula2.md``), the monitor's held-age
    threshold: ``S = sqrt((r_m + r_o)^2 + r_v^2)`` (m), the ownship's noise
    bound ``b`` and speed bound ``v_m`` (m, m/s), the obstacle's noise bound
    ``b_o`` (m) and the filtered-rate bound ``v_o`` the certificate used
    (m/s).  ``None`` where the record does not carry them (records built
    before formula 2): the engine then takes them from the registry's
    current parameters of the two vehicles.

    Formula 2 certificates (``formula_name`` ``utm/held-age-bound``) also
    state the loss run ``n_max`` they were built for, the held-age bound
    ``age_bound_s = tau_dm + (n_max + 1) T_s`` (s) within which they hold and
    ``run_probability_per_hour``, the stated probability of a longer run in
    a flight hour; ``None`` for formula 1.
    """

    certificate_id: str
    ownship_id: str
    obstacle_id: str
    r_s: float
    r_o: float
    T_s: float
    tau_dm: float
    theta_m: float
    valid_from_ns: int = 0
    valid_until_ns: int | None = None
    revoked: bool = False
    formula_name: str = FORMULA_NAME
    S: float | None = None
    b: float | None = None
    b_o: float | None = None
    v_m: float | None = None
    v_o: float | None = None
    n_max: int | None = None
    age_bound_s: float | None = None
    run_probability_per_hour: float | None = None
    v_bo: float | None = None
    """The obstacle's noise-rate bound the certificate used (m/s); with ``b_o``, what its live accuracy
    categories are held to when ``uncertainty_policy`` is set."""
    uncertainty_policy: str | None = None
    """The policy (``name@version``) under which the certificate's bounds came from source accuracy figures;
    ``None`` when they were declared (:mod:`utm.wire.uncertainty`)."""


_CERT_FLOATS = (
    "r_s",
    "r_o",
    "T_s",
    "tau_dm",
    "theta_m",
    "S",
    "b",
    "b_o",
    "v_m",
    "v_o",
    "n_max",
    "age_bound_s",
    "run_probability_per_hour",
)
"""Columns of :class:`CertIndex` (``None`` becomes NaN)."""

_HELD_AGE_INPUTS = ("S", "b", "b_o", "v_m", "v_o")


@dataclass(frozen=True)
class RegistrySnapshot:
    """Vehicles and certificates as read from the registry at one time."""

    vehicles: tuple[VehicleParams, ...] = ()
    certificates: tuple[CertificateRecord, ...] = ()
    version: str = field(default="")

    def by_id(self) -> dict[str, VehicleParams]:
        return {v.vehicle_id: v for v in self.vehicles}

    def owners(self) -> dict[str, str]:
        """Vehicle id -> registered operator, for the vehicles whose operator the snapshot names."""
        return {v.vehicle_id: v.operator_id for v in self.vehicles if v.operator_id is not None}


def pair_key(own: npt.NDArray[np.intp], obs: npt.NDArray[np.intp]) -> IntArray:
    """One int64 per directed pair of track rows."""
    return own.astype(np.int64) * (1 << 32) + obs.astype(np.int64)


class ParamTable:
    """Registry parameters per track row (NaN-free; ``registered`` / ``complete`` say what is real)."""

    def __init__(self) -> None:
        self.registered: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)
        self.is_uav: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)
        self.complete: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)
        self.values: dict[str, FloatArray] = {name: np.zeros(0) for name in _PARAMS}
        self.kinematic: FloatArray = np.zeros((0, 3))
        """Per row ``(speed, speed_noise, noise)`` of the plausibility gate; NaN where the parameters are incomplete.

        Speed: ``v_m`` of a UAV, ``v_o`` of an obstacle; ``speed_noise = max(v_b, v_bo)``; ``noise = max(b, b_o)``."""
        self._by_id: dict[str, VehicleParams] = {}

    def grow(self, capacity: int) -> None:
        old = self.registered.shape[0]
        if capacity <= old:
            return
        for name in ("registered", "is_uav", "complete"):
            arr = np.zeros(capacity, dtype=bool)
            arr[:old] = getattr(self, name)
            setattr(self, name, arr)
        for name in _PARAMS:
            arr = np.full(capacity, _FILL.get(name, 0.0))
            arr[:old] = self.values[name]
            self.values[name] = arr
        kin = np.full((capacity, 3), np.nan)
        kin[:old] = self.kinematic
        self.kinematic = kin

    def load(self, snapshot: RegistrySnapshot, tracks: TrackTable) -> None:
        """Replace every row's parameters from ``snapshot``."""
        self._by_id = snapshot.by_id()
        self.fill(list(range(len(tracks))), tracks)

    def fill(self, rows: list[int], tracks: TrackTable) -> None:
        """(Re)fill ``rows`` (e.g. newly created tracks) from the loaded snapshot."""
        if not rows:
            return
        idx = np.asarray(rows, dtype=np.intp)
        found = [self._by_id.get(tracks.ids[row]) for row in rows]
        self.registered[idx] = [p is not None for p in found]
        self.is_uav[idx] = [bool(p and p.is_uav) for p in found]
        self.complete[idx] = [bool(p and p.complete) for p in found]
        for name in _PARAMS:
            col = np.array([getattr(p, name) if p is not None else None for p in found], dtype=np.float64)
            self.values[name][idx] = np.where(np.isfinite(col), col, _FILL.get(name, 0.0))
        v, uav, ok = self.values, self.is_uav[idx], self.complete[idx]
        kin = np.column_stack(
            [
                np.where(uav, v["v_m"][idx], v["v_o"][idx]),
                np.maximum(v["v_b"][idx], v["v_bo"][idx]),
                np.maximum(v["b"][idx], v["b_o"][idx]),
            ]
        )
        self.kinematic[idx] = np.where(ok[:, None], kin, np.nan)

    def fleet(self, n: int) -> Fleet:
        """The first ``n`` rows as a :class:`utm.core.Fleet` (for :func:`utm.core.certify_pairs`)."""
        v = {name: self.values[name][:n] for name in _PARAMS}
        return Fleet(is_uav=self.is_uav[:n], **v)


@dataclass
class _CertArrays:
    key: IntArray
    order: npt.NDArray[np.intp]


class CertIndex:
    """Certificates keyed by directed pair of track rows; lookup of the one in force at a time.

    Every :data:`_CERT_FLOATS` field is a float array aligned with
    :attr:`records` (NaN where the record has ``None``: ``n_max``,
    ``age_bound_s`` and ``run_probability_per_hour`` of formula 1, Theorem
    A' inputs that neither the record nor the registry provide).
    ``row_speed`` is, per track row, the largest ``v_m`` (as ownship) or
    ``v_o`` (as obstacle) of any indexed certificate (m/s, 0 if none): what
    bounds the age terms of the held-age threshold in the candidate search.
    """

    def __init__(self) -> None:
        self.records: list[CertificateRecord] = []
        self._key = np.zeros(0, dtype=np.int64)
        self._from = np.zeros(0, dtype=np.int64)
        self._until = np.zeros(0, dtype=np.int64)
        self._revoked = np.zeros(0, dtype=bool)
        self.r_s: FloatArray = np.zeros(0)
        self.r_o: FloatArray = np.zeros(0)
        self.T_s: FloatArray = np.zeros(0)
        self.tau_dm: FloatArray = np.zeros(0)
        self.theta_m: FloatArray = np.zeros(0)
        self.S: FloatArray = np.zeros(0)
        self.b: FloatArray = np.zeros(0)
        self.b_o: FloatArray = np.zeros(0)
        self.v_m: FloatArray = np.zeros(0)
        self.v_o: FloatArray = np.zeros(0)
        self.n_max: FloatArray = np.zeros(0)
        self.age_bound_s: FloatArray = np.zeros(0)
        self.run_probability_per_hour: FloatArray = np.zeros(0)
        self.row_speed: FloatArray = np.zeros(0)
        self.obs_row: npt.NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        self.own_row: npt.NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        self._active: _CertArrays | None = None
        self._valid_until_ns = 0
        self._valid_since = 0

    def build(
        self, certificates: tuple[CertificateRecord, ...], tracks: TrackTable, params: ParamTable | None = None
    ) -> None:
        """Index the certificates whose two vehicles both have a track.

        Theorem A' inputs a record lacks are taken from ``params`` (the
        registry's current parameters of the two vehicles) when both are
        complete; otherwise they stay NaN and the pair is not judged under
        the held-age threshold.
        """
        keep = []
        own, obs = [], []
        for cert in certificates:
            i, j = tracks.index_of(cert.ownship_id), tracks.index_of(cert.obstacle_id)
            if i is None or j is None:
                continue
            keep.append(cert)
            own.append(i)
            obs.append(j)
        self.records = keep
        self.own_row = np.asarray(own, dtype=np.intp)
        self.obs_row = np.asarray(obs, dtype=np.intp)
        self._key = pair_key(self.own_row, self.obs_row)
        never = np.iinfo(np.int64).max
        self._from = np.asarray([c.valid_from_ns for c in keep], dtype=np.int64)
        self._until = np.asarray([never if c.valid_until_ns is None else c.valid_until_ns for c in keep], np.int64)
        self._revoked = np.asarray([c.revoked for c in keep], dtype=bool)
        for f in fields(CertificateRecord):
            if f.name in _CERT_FLOATS:
                col = [getattr(c, f.name) for c in keep]
                setattr(self, f.name, np.asarray([np.nan if x is None else x for x in col], dtype=np.float64))
        if params is not None and keep:
            self._fill_from_params(params)
        self.row_speed = np.zeros(len(tracks))
        if keep:
            np.maximum.at(self.row_speed, self.own_row, np.nan_to_num(self.v_m))
            np.maximum.at(self.row_speed, self.obs_row, np.nan_to_num(self.v_o))
        self._active = None

    def _fill_from_params(self, params: ParamTable) -> None:
        """Theorem A' inputs from the registry's parameters where the records lack them."""
        i, j = self.own_row, self.obs_row
        missing = np.zeros(i.size, dtype=bool)
        for name in _HELD_AGE_INPUTS:
            missing |= ~np.isfinite(getattr(self, name))
        ok = missing & params.is_uav[i] & params.complete[i] & params.complete[j]
        if not ok.any():
            return
        k = np.flatnonzero(ok)  # only complete rows: the others may hold values outside the domain
        i, j = i[k], j[k]
        v = params.values
        l_i = v["l"][i]
        v_o = np.where(params.is_uav[j], filtered_rate_bound(v["v_m"][j], v["l"][j], l_i), v["v_o"][j])
        S = separation_core(v["radius"][i], self.r_o[k], (v["v_m"][i] + v_o) / l_i)
        found = {"S": S, "b": v["b"][i], "b_o": v["b_o"][j], "v_m": v["v_m"][i], "v_o": v_o}
        for name in _HELD_AGE_INPUTS:
            arr = getattr(self, name).copy()
            take = ~np.isfinite(arr[k])
            arr[k[take]] = found[name][take]
            setattr(self, name, arr)

    def held_age_core(self, idx: npt.NDArray[np.intp]) -> float:
        """Largest ``S + b + b_o`` (m) among records ``idx`` (0 if none is judgeable)."""
        if idx.size == 0:
            return 0.0
        core = self.S[idx] + self.b[idx] + self.b_o[idx]
        core = core[np.isfinite(core)]
        return float(core.max()) if core.size else 0.0

    def in_force(self, now_ns: int) -> npt.NDArray[np.intp]:
        """Rows of :attr:`records` in force at ``now_ns`` (one per pair: the latest issued)."""
        return self._arrays(now_ns).order

    def lookup(self, keys: IntArray, now_ns: int) -> npt.NDArray[np.intp]:
        """Record index of the certificate in force for each pair key, ``-1`` where none."""
        active = self._arrays(now_ns)
        if active.key.size == 0:
            return np.full(keys.shape, -1, dtype=np.intp)
        pos = np.searchsorted(active.key, keys)
        pos_c = np.minimum(pos, active.key.size - 1)
        hit = active.key[pos_c] == keys
        return np.where(hit, active.order[pos_c], -1)

    def _arrays(self, now_ns: int) -> _CertArrays:
        if self._active is not None and now_ns < self._valid_until_ns and now_ns >= self._valid_since:
            return self._active
        ok = (self._from <= now_ns) & (now_ns < self._until) & ~self._revoked
        idx = np.flatnonzero(ok)
        # sort by key then issue time; keep the last of each key
        order = idx[np.lexsort((self._from[idx], self._key[idx]))]
        keys = self._key[order]
        last = np.r_[keys[1:] != keys[:-1], True] if keys.size else np.zeros(0, dtype=bool)
        self._active = _CertArrays(key=keys[last], order=order[last].astype(np.intp))
        future = np.r_[self._from[self._from > now_ns], self._until[self._until > now_ns]]
        self._valid_until_ns = int(future.min()) if future.size else np.iinfo(np.int64).max
        self._valid_since = now_ns
        return self._active
