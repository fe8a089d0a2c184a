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

from utm.core import Fleet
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
    as written in the certificate's inputs snapshot.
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


@dataclass(frozen=True)
class RegistrySnapshot:
    """Vehicles and certificates as read from the registry at one time."""

    vehicles: tuple[VehicleParams, ...] = ()
    certificates: tuple[CertificateRecord, ...] = ()
    version: str = field(default="")

    def by_id(self) -> dict[str, VehicleParams]:
        return {v.vehicle_id: v for v in self.vehicles}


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

    def fleet(self, n: int) -> Fleet:
        """The first ``n`` rows as a :class:`utm.core.Fleet` (for :func:`utm.core.certify_pairs`)."""
        v = {name: self.values[name][:n] for name in _PARAMS}
        return Fleet(is_uav=self.is_uav[:n], **v)


@dataclass
class _CertArrays:
    key: IntArray
    order: npt.NDArray[np.intp]


class CertIndex:
    """Certificates keyed by directed pair of track rows; lookup of the one in force at a time."""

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
        self.obs_row: npt.NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        self.own_row: npt.NDArray[np.intp] = np.zeros(0, dtype=np.intp)
        self._active: _CertArrays | None = None
        self._valid_until_ns = 0
        self._valid_since = 0

    def build(self, certificates: tuple[CertificateRecord, ...], tracks: TrackTable) -> None:
        """Index the certificates whose two vehicles both have a track."""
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
            if f.name in ("r_s", "r_o", "T_s", "tau_dm", "theta_m"):
                setattr(self, f.name, np.asarray([getattr(c, f.name) for c in keep], dtype=np.float64))
        self._active = None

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
