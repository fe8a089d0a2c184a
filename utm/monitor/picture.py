"""A read-only traffic picture of the monitor's engine, for live displays (the web page) and replays.

:func:`take_picture` copies what a display needs out of a
:class:`~utm.monitor.engine.MonitorEngine` — every recent track with its
stale flag and radii, the open conflicts with their ``||e_o||`` and radius,
the open link-assumption alerts, the certificates in force — into an
immutable :class:`TrackPicture`.  It must run on the thread that owns the
engine (the monitor's worker), so it never sees a half-updated state.

:class:`PictureTap` is how the monitor service offers pictures without
slowing down: a picture is built only while someone watches (``viewers``
> 0) and at most every ``min_interval_s``; readers take ``latest`` (a
reference swap, no lock on the monitor's side).  Building one costs a few
array copies of length N (``bench/bench_web.py`` measures it).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.monitor.alerts import KIND_NAMES
from utm.monitor.config import stale_after_array
from utm.monitor.engine import MonitorEngine
from utm.monitor.snapshot import pair_key

__all__ = ["PairValue", "PictureTap", "TrackPicture", "pair_value", "take_picture"]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IntpArray = npt.NDArray[np.intp]

FLAG_UAV, FLAG_REGISTERED, FLAG_COMPLETE, FLAG_STALE = 1, 2, 4, 8
"""Bits of :attr:`TrackPicture.flags`."""


@dataclass(frozen=True)
class Conflicts:
    """Open directed pairs (advisory, violation, uncertified) at the picture's time, arrays of shape ``(c,)``.

    ``radius`` is ``r_s + r_o`` (m, NaN when no radius applies); ``cert_ids[k]``
    the certificate judged against (``None`` when uncertified).
    """

    own: IntpArray
    obs: IntpArray
    kind: tuple[str, ...]
    e_norm: FloatArray
    radius: FloatArray
    r_s: FloatArray
    since_ns: npt.NDArray[np.int64]
    cert_ids: tuple[str | None, ...]


@dataclass(frozen=True)
class AssumptionAlert:
    """An open ``assumption_violated`` state: the certificate, its pair (track rows) and which assumptions fail."""

    certificate_id: str
    own: int
    obs: int
    reasons: tuple[str, ...]


@dataclass(frozen=True)
class TrackPicture:
    """What the monitor knows at ``t_ns``, ready to display.  Arrays are indexed like ``rows``, shape ``(m,)``.

    - ``rows``: track rows (stable ids of vehicles: ``ids[row]``), sorted;
      only tracks received within ``track_expiry_s``;
    - ``pos`` / ``vel`` ``(m, 3)``: ENU position (m) and velocity (m/s), hold-last-value;
    - ``age_s``: data age ``t - send time`` (s); ``flags``: :data:`FLAG_UAV` ... :data:`FLAG_STALE`;
    - ``radius``: ``r_m`` of a UAV, ``r_o`` of an obstacle (m, NaN if unregistered);
    - ``r_s_max``: the largest certified ``r_s`` among the certificates in force with this
      vehicle as ownship (m, NaN if none); ``l``: maneuver constant (1/s, NaN if unknown).

    ``ids`` is the track table's append-only id list (rows below ``n_ids`` are final).
    """

    t_ns: int
    ids: Sequence[str]
    n_ids: int
    rows: IntpArray
    pos: FloatArray
    vel: FloatArray
    age_s: FloatArray
    flags: npt.NDArray[np.uint8]
    radius: FloatArray
    r_s_max: FloatArray
    l: FloatArray
    conflicts: Conflicts
    assumptions: tuple[AssumptionAlert, ...]
    cert_own: IntpArray
    cert_obs: IntpArray
    cert_r_s: FloatArray
    cert_r_o: FloatArray
    cert_ids: tuple[str, ...]
    eval_key: npt.NDArray[np.int64]
    eval_e_norm: FloatArray
    eval_radius: FloatArray

    def __len__(self) -> int:
        return int(self.rows.size)

    def index_of_rows(self, rows: npt.ArrayLike) -> IntpArray:
        """Positions of track ``rows`` in this picture's arrays, ``-1`` where absent."""
        r = np.asarray(rows, dtype=np.intp)
        if self.rows.size == 0:
            return np.full(r.shape, -1, dtype=np.intp)
        pos = np.minimum(np.searchsorted(self.rows, r), self.rows.size - 1)
        return np.where(self.rows[pos] == r, pos, -1).astype(np.intp)


def take_picture(engine: MonitorEngine, now_ns: int) -> TrackPicture:
    """Copy a :class:`TrackPicture` out of ``engine`` at ``now_ns`` (call on the engine's own thread)."""
    cfg, tracks, params, certs = engine.config, engine.tracks, engine.params, engine.certs
    engine._refresh_certs()
    n = len(tracks)
    rows = tracks.active(now_ns, cfg.track_expiry_s).astype(np.intp)
    v = params.values
    complete = params.complete[rows]
    is_uav = params.is_uav[rows]
    registered = params.registered[rows]
    stale_after = np.where(
        complete,
        stale_after_array(
            v["T_s"][rows], v["theta_m"][rows], v["tau_dm"][rows], cfg.stale_alpha, cfg.stale_tolerance_s
        ),
        cfg.default_stale_s,
    )
    stale = (now_ns - tracks.recv_ns[rows]) * 1e-9 > stale_after
    flags = (is_uav * FLAG_UAV + registered * FLAG_REGISTERED + complete * FLAG_COMPLETE + stale * FLAG_STALE).astype(
        np.uint8
    )
    radius = np.where(registered, v["radius"][rows], np.nan)
    l_row = np.where(is_uav & complete, v["l"][rows], np.nan)

    idx = certs.in_force(now_ns)
    r_s_row = np.full(n, -np.inf)
    if idx.size:
        np.maximum.at(r_s_row, certs.own_row[idx], certs.r_s[idx])
    r_s_max = r_s_row[rows]
    r_s_max[~np.isfinite(r_s_max)] = np.nan
    cert_ids = tuple(certs.records[int(c)].certificate_id for c in idx)

    return TrackPicture(
        t_ns=now_ns,
        ids=tracks.ids,
        n_ids=n,
        rows=rows,
        pos=tracks.pos[rows].copy(),
        vel=tracks.vel[rows].copy(),
        age_s=((now_ns - tracks.send_ns[rows]) * 1e-9).astype(np.float64),
        flags=flags,
        radius=radius,
        r_s_max=r_s_max,
        l=l_row,
        conflicts=_conflicts(engine),
        assumptions=_assumptions(engine, dict(zip(cert_ids, idx.tolist(), strict=True))),
        cert_own=certs.own_row[idx].copy(),
        cert_obs=certs.obs_row[idx].copy(),
        cert_r_s=certs.r_s[idx].copy(),
        cert_r_o=certs.r_o[idx].copy(),
        cert_ids=cert_ids,
        eval_key=engine._last_eval.key,
        eval_e_norm=engine._last_eval.e_norm,
        eval_radius=engine._last_eval.radius,
    )


def _conflicts(engine: MonitorEngine) -> Conflicts:
    ev, states = engine._last_eval, engine.states
    keys = states.key
    if len(ev) and keys.size:
        pos = np.minimum(np.searchsorted(ev.key, keys), len(ev) - 1)
        hit = ev.key[pos] == keys
    else:
        pos = np.zeros(keys.size, dtype=np.intp)
        hit = np.zeros(keys.size, dtype=bool)
    p = pos[hit]
    records = engine.certs.records
    cert = ev.cert[p] if p.size else np.zeros(0, dtype=np.intp)
    return Conflicts(
        own=ev.own[p].copy() if p.size else np.zeros(0, dtype=np.intp),
        obs=ev.obs[p].copy() if p.size else np.zeros(0, dtype=np.intp),
        kind=tuple(KIND_NAMES[int(s)] for s in states.state[hit]),
        e_norm=ev.e_norm[p].copy() if p.size else np.zeros(0),
        radius=ev.radius[p].copy() if p.size else np.zeros(0),
        r_s=ev.r_s[p].copy() if p.size else np.zeros(0),
        since_ns=states.since_ns[hit].copy(),
        cert_ids=tuple(records[int(c)].certificate_id if c >= 0 else None for c in cert),
    )


def _assumptions(engine: MonitorEngine, in_force: dict[str, int]) -> tuple[AssumptionAlert, ...]:
    certs = engine.certs
    out = []
    for cert_id, reasons in sorted(engine.linkcheck.state.items()):
        c = in_force.get(cert_id)
        if c is None:
            continue
        out.append(AssumptionAlert(cert_id, int(certs.own_row[c]), int(certs.obs_row[c]), tuple(sorted(reasons))))
    return tuple(out)


@dataclass(frozen=True)
class PairValue:
    """The directed pair ``own <- obs`` (track rows) at a picture's time.

    ``e_norm`` is ``||e_o||`` (m) with both filtered positions built with the
    ownship's ``l`` — the monitor's own value when the pair was evaluated in the
    last cycle, else the same formula on the picture's tracks; ``radius`` is
    ``r_s + r_o`` of the certificate in force (m, NaN if none).
    """

    own: int
    obs: int
    e_norm: float
    radius: float
    r_s: float
    certificate_id: str | None
    kind: str


def pair_value(picture: TrackPicture, own: int, obs: int) -> PairValue | None:
    """Values of the directed pair ``own <- obs``, or ``None`` when either track is not in the picture."""
    where = picture.index_of_rows([own, obs])
    if (where < 0).any() or own == obs:
        return None
    a, b = int(where[0]), int(where[1])
    key = int(pair_key(np.asarray([own]), np.asarray([obs]))[0])
    hit = np.flatnonzero((picture.cert_own == own) & (picture.cert_obs == obs))
    c = int(hit[-1]) if hit.size else -1
    r_s = float(picture.cert_r_s[c]) if c >= 0 else float("nan")
    radius = r_s + float(picture.cert_r_o[c]) if c >= 0 else float("nan")
    k = int(np.searchsorted(picture.eval_key, key)) if picture.eval_key.size else 0
    if k < picture.eval_key.size and int(picture.eval_key[k]) == key:
        e_norm = float(picture.eval_e_norm[k])
    else:
        l_own = picture.l[a]
        inv_l = 1.0 / l_own if np.isfinite(l_own) and l_own > 0 else 0.0
        e = (picture.pos[a] - picture.pos[b]) + (picture.vel[a] - picture.vel[b]) * inv_l
        e_norm = float(np.linalg.norm(e))
    cf = picture.conflicts
    kind = "clear"
    match = np.flatnonzero((cf.own == own) & (cf.obs == obs))
    if match.size:
        kind = cf.kind[int(match[0])]
    return PairValue(own, obs, e_norm, radius, r_s, picture.cert_ids[c] if c >= 0 else None, kind)


class PictureTap:
    """Latest :class:`TrackPicture` of a running monitor, built only while someone watches.

    The monitor calls :meth:`offer` at the end of every cycle on its own
    thread; displays wrap their lifetime in :meth:`watching` and read
    :attr:`latest`.  A failure to build a picture is logged and counted, never
    raised into the monitor's cycle.
    """

    def __init__(self, min_interval_s: float = 0.1) -> None:
        if not min_interval_s >= 0:
            raise ValueError("min_interval_s must be >= 0")
        self.min_interval_ns = int(min_interval_s * 1e9)
        self.latest: TrackPicture | None = None
        self.built = 0
        self.failed = 0
        self._viewers = 0
        self._lock = threading.Lock()
        self._next_ns = 0

    @property
    def viewers(self) -> int:
        return self._viewers

    @contextlib.contextmanager
    def watching(self) -> Iterator[PictureTap]:
        """Count one viewer for the duration of the ``with`` block."""
        with self._lock:
            self._viewers += 1
        try:
            yield self
        finally:
            with self._lock:
                self._viewers -= 1
                if self._viewers == 0:
                    self.latest = None

    def offer(self, engine: MonitorEngine, now_ns: int) -> None:
        """Build a picture of ``engine`` at ``now_ns`` if someone watches and one is due."""
        if self._viewers <= 0 or now_ns < self._next_ns:
            return
        self._next_ns = now_ns + self.min_interval_ns
        try:
            self.latest = take_picture(engine, now_ns)
            self.built += 1
        except Exception:  # a display must never stop the monitor
            self.failed += 1
            logger.exception("building the traffic picture failed")
