"""The monitor's pure engine: tracks in, alerts out, with time injected by the caller.

:class:`MonitorEngine` performs no I/O and reads no clock: every receive
time comes with the observations and every evaluation time is an argument.
Given the same inputs in the same order with the same times, it emits the
same alerts with the same ids — which is what makes a recorded run
replayable through a fresh engine (the audit's ``utm audit replay``).

Cycle (:meth:`MonitorEngine.evaluate`):

1. active tracks (received within ``track_expiry_s``);
2. candidate pairs from a k-d tree over filtered positions
   (:mod:`utm.monitor.candidates`), plus every pair still open;
3. both directions judged (:mod:`utm.monitor.evaluate`): under ``threshold="held_age"``
   (default) the latest estimates against Theorem A' with both held ages; under ``fixed``
   each ownship estimate against the obstacle estimate held when it was sent
   (:mod:`utm.monitor.history`) and ``r_s + r_o``;
4. hysteretic state machine (:mod:`utm.monitor.alerts`), one alert per transition.

Link assumptions are checked by :meth:`MonitorEngine.check_links`
(:mod:`utm.monitor.linkcheck`), typically once a second.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.monitor.alerts import (
    CLEAR,
    KIND_NAMES,
    UNCERTIFIED,
    AlertEvent,
    ConflictStates,
    alert_id,
)
from utm.monitor.candidates import candidate_pairs, inverse_l, query_radius, tree_points
from utm.monitor.config import MonitorConfig
from utm.monitor.evaluate import (
    PairEvaluation,
    directed_pairs,
    evaluate_pairs,
    possible_ownship,
)
from utm.monitor.history import StateHistory
from utm.monitor.ingest import AcceptResult, KinematicBounds, Observations, Rejection, validate_and_apply
from utm.monitor.linkcheck import LinkCheck, LinkChecker
from utm.monitor.linkhealth import LinkHealth
from utm.monitor.reach import age_reach, exit_bounds
from utm.monitor.snapshot import CertIndex, ParamTable, RegistrySnapshot, pair_key
from utm.monitor.tracks import TrackTable

__all__ = ["CycleResult", "MonitorEngine"]

logger = logging.getLogger(__name__)

_LOW = np.int64((1 << 32) - 1)


@dataclass(frozen=True)
class CycleResult:
    """Alerts of one evaluation cycle and its sizes."""

    alerts: list[AlertEvent]
    eval_time_ns: int
    tracks: int
    active: int
    candidates: int
    directed_pairs: int
    query_radius_m: float


class MonitorEngine:
    """Track table, registry view, conflict states and link health of one airspace."""

    def __init__(self, config: MonitorConfig | None = None, snapshot: RegistrySnapshot | None = None) -> None:
        self.config = config or MonitorConfig()
        self.tracks = TrackTable()
        self.links = LinkHealth(self.config.link_window)
        self.params = ParamTable()
        self.tracks.on_grow(self.links)
        self.tracks.on_grow(self.params)
        # only ownship-time alignment (threshold "fixed") reads the history: none kept otherwise (1.3 kB a track)
        aligned = self.config.align_ownship_time and self.config.threshold == "fixed"
        self.history = StateHistory(self.config.history_depth if aligned else 0, self.config.history_step_s)
        self.tracks.on_grow(self.history)
        self.certs = CertIndex()
        self.states = ConflictStates()
        self.counters: Counter[str] = Counter()
        self.rejections: deque[Rejection] = deque(maxlen=self.config.max_rejections_kept)
        self.snapshot = RegistrySnapshot()
        self.watches_accuracy = False
        """Whether a certificate in the snapshot took its bounds from source figures: only then do the states'
        accuracy categories need decoding (:meth:`utm.monitor.linkcheck.LinkChecker` holds them to those bounds)."""
        self._certs_dirty = True
        self._last_eval = PairEvaluation.empty()
        self._last_eval_ns = 0
        self.linkcheck = LinkChecker(self)
        self._default_kinematic = np.array([self.config.plausible_speed_mps, 0.0, self.config.plausible_noise_m])
        self._bounds = (
            KinematicBounds(
                self._kinematic_bounds,
                self.config.plausibility_margin_m,
                self.config.plausibility_slack,
                horizon_s=self.config.track_expiry_s,
            )
            if self.config.plausibility
            else None
        )
        if snapshot is not None:
            self.load_snapshot(snapshot)

    # -- inputs -----------------------------------------------------------------------------

    def load_snapshot(self, snapshot: RegistrySnapshot) -> None:
        """Use ``snapshot`` (vehicles and certificates) from now on."""
        self.snapshot = snapshot
        self.watches_accuracy = any(c.uncertainty_policy is not None for c in snapshot.certificates)
        self.tracks.set_registry_owners(snapshot.owners())
        self.params.load(snapshot, self.tracks)
        self._certs_dirty = True

    def _kinematic_bounds(
        self, rows: npt.NDArray[np.intp]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Per row: speed bound (``v_m`` of a UAV, ``v_o`` of an obstacle), estimate-error rate and error bounds.

        The error bounds are the larger of the vehicle's own (``v_b``, ``b``) and its broadcast's
        (``v_bo``, ``b_o``).  Rows without complete registered parameters get the configured defaults.
        """
        k = self.params.kinematic[rows]
        missing = np.isnan(k)
        if missing.any():
            k = np.where(missing, self._default_kinematic, k)
        return k[:, 0], k[:, 1], k[:, 2]

    def operator_of(self, vehicle_id: str) -> str | None:
        """Operator of ``vehicle_id``: its track's owner, else the registry's; ``None`` if neither is known.

        The operator chunk of the keys its alerts (as ownship) and link reports go out on.
        """
        row = self.tracks.index_of(vehicle_id)
        owner = self.tracks.owner_of(row) if row is not None else None
        return owner if owner is not None else self.tracks.registered_owner(vehicle_id)

    def count_rejection(
        self,
        kind: str,
        vehicle_id: str = "",
        seq: int = -1,
        recv_ns: int = 0,
        detail: str = "",
        key: str = "",
        payload_size: int = 0,
    ) -> None:
        """Count a packet rejected before it became an observation (the wire decoder's reasons)."""
        self.counters[kind] += 1
        self.rejections.append(Rejection(kind, vehicle_id, seq, recv_ns, detail, key, payload_size))

    def ingest(self, obs: Observations) -> AcceptResult:
        """Validate ``obs`` and apply the accepted states to the tracks and link statistics."""
        cfg = self.config
        res = validate_and_apply(
            self.tracks,
            obs,
            airspace=cfg.airspace,
            clock_tolerance_s=cfg.clock_tolerance_s,
            replay_window=cfg.replay_window,
            bounds=self._bounds,
        )
        if res.created_rows:
            self.params.fill(res.created_rows, self.tracks)
            self._certs_dirty = True
        if res.reset_rows.size:
            self.links.reset(res.reset_rows)
            self.history.reset(res.reset_rows)
        up = res.updated_rows
        t = self.tracks
        self.history.record(up, t.recv_ns[up], t.send_ns[up], t.pos[up], t.vel[up])
        li = res.link_index
        self.links.record(res.link_rows, obs.seq[li], obs.send_ns[li], obs.recv_ns[li])
        self.counters.update(res.counts)
        self.rejections.extend(res.rejections)
        if res.accepted.size:
            rows = res.link_rows
            unknown = int((~self.params.registered[rows]).sum())
            if unknown:
                self.counters["unknown_vehicle"] += unknown
        self.counters["accepted"] += int(res.accepted.size)
        return res

    def drain_rejections(self) -> list[Rejection]:
        """Rejections kept since the last drain (bounded by ``max_rejections_kept``)."""
        out = list(self.rejections)
        self.rejections.clear()
        return out

    # -- evaluation -------------------------------------------------------------------------

    def _refresh_certs(self) -> None:
        if self._certs_dirty:
            self.certs.build(self.snapshot.certificates, self.tracks, self.params)
            self._certs_dirty = False

    def evaluate(self, now_ns: int) -> CycleResult:
        """One evaluation cycle at ``now_ns``: alerts for every state transition."""
        cfg = self.config
        self._refresh_certs()
        tracks, params = self.tracks, self.params
        n = len(tracks)
        active = tracks.active(now_ns, cfg.track_expiry_s)
        pos, vel = tracks.pos[:n], tracks.vel[:n]
        has_l = params.is_uav[active] & params.complete[active]
        inv_l = inverse_l(params.values["l"][active], has_l)
        points = tree_points(pos[active], vel[active], inv_l)
        speed = np.linalg.norm(vel[active], axis=1)
        owners = possible_ownship(params, active)
        judged_exit, prox_exit = exit_bounds(cfg, self.certs, params, active, now_ns)
        max_threshold = max(judged_exit, prox_exit)
        radius = query_radius(max_threshold, speed, inv_l, owners)
        held = cfg.threshold == "held_age"
        # under held_age the ages cover the ownship's delay, so no alignment (and no shift for it)
        align = cfg.align_ownship_time and not held
        reach = age_reach(cfg, self.certs, params, tracks, active, now_ns) if held else None
        shift = 0.0
        if align and owners.any() and speed.size:
            # An aligned obstacle estimate is older than the current one: its position by at most
            # s_max * (ownship age), its velocity term v / l_i by at most 2 s_max / l_i.
            span_s = cfg.history_depth * cfg.history_step_s
            age_s = min(span_s, max(0.0, (now_ns - int(tracks.send_ns[active[owners]].min())) * 1e-9))
            s_max = float(speed.max())
            shift = s_max * age_s + 2.0 * s_max * float(inv_l.max(initial=0.0))
            radius += shift
        if reach is None:
            local = candidate_pairs(points, radius)
        else:
            # the age terms raise only judged thresholds; the uncertified proximity is a floor without them
            radius = query_radius(judged_exit, speed, inv_l, owners)
            floor = query_radius(prox_exit, speed, inv_l, owners)
            local = candidate_pairs(points, radius, reach, floor_m=floor)
        own, obs = directed_pairs(active[local], params)
        # every open pair whose tracks are still active is evaluated too, so it can clear
        is_active = np.zeros(n, dtype=bool)
        is_active[active] = True
        o_own = (self.states.key >> 32).astype(np.intp)
        o_obs = (self.states.key & _LOW).astype(np.intp)
        alive = is_active[o_own] & is_active[o_obs] if o_own.size else np.zeros(0, dtype=bool)
        # an open pair whose ownship turned out (registry reload) to be a non-cooperative obstacle is no
        # longer a pair to judge: leaving it out of the evaluation clears it (see _expired_alert)
        alive &= possible_ownship(params, o_own) if o_own.size else alive
        # candidate directed pairs are unique by construction; add the open ones they miss, sort by key
        keys = pair_key(own, obs)
        order = np.argsort(keys, kind="stable")
        keys, own, obs = keys[order], own[order], obs[order]
        o_keys = self.states.key[alive]
        if o_keys.size:
            pos_ = np.minimum(np.searchsorted(keys, o_keys), max(keys.size - 1, 0))
            missing = (keys[pos_] != o_keys) if keys.size else np.ones(o_keys.size, dtype=bool)
            if missing.any():
                own = np.r_[own, o_own[alive][missing]].astype(np.intp)
                obs = np.r_[obs, o_obs[alive][missing]].astype(np.intp)
                order = np.argsort(pair_key(own, obs), kind="stable")
                own, obs = own[order], obs[order]
        obs_pos, obs_vel, obs_send = pos[obs], vel[obs], tracks.send_ns[obs]
        if align and own.size:
            obs_pos, obs_vel, obs_send = self._aligned(own, obs, obs_pos, obs_vel, obs_send, max_threshold + shift)
        ev = evaluate_pairs(
            own,
            obs,
            pos=pos,
            vel=vel,
            params=params,
            certs=self.certs,
            policy=cfg.policy,
            now_ns=now_ns,
            n_rows=n,
            obs_pos=obs_pos,
            obs_vel=obs_vel,
            obs_send_ns=obs_send,
            threshold=cfg.threshold,
            send_ns=tracks.send_ns[:n],
            age_margin_s=cfg.age_margin_s,
        )
        tr = self.states.step(ev, now_ns, cfg)
        alerts = [
            self._transition_alert(ev, int(k), int(o), int(s), now_ns)
            for k, o, s in zip(tr.index, tr.old, tr.new, strict=True)
        ]
        for key, old in zip(tr.expired_key.tolist(), tr.expired_state.tolist(), strict=True):
            alerts.append(self._expired_alert(int(key), int(old), now_ns))
        # by ids, not track rows: rows depend on arrival order, ids do not
        alerts.sort(key=lambda a: (a.ownship_id, a.obstacle_id or "", a.kind))
        self._last_eval, self._last_eval_ns = ev, now_ns
        self.counters["cycles"] += 1
        self.counters["alerts"] += len(alerts)
        return CycleResult(
            alerts=alerts,
            eval_time_ns=now_ns,
            tracks=n,
            active=int(active.size),
            candidates=int(local.shape[0]),
            directed_pairs=len(ev),
            query_radius_m=max(floor, radius + 2.0 * float(reach.max(initial=0.0))) if reach is not None else radius,
        )

    def _aligned(
        self,
        own: npt.NDArray[np.intp],
        obs: npt.NDArray[np.intp],
        obs_pos: npt.NDArray[np.float64],
        obs_vel: npt.NDArray[np.float64],
        obs_send: npt.NDArray[np.int64],
        reach_m: float,
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Obstacle estimates held at each ownship estimate's send time (:mod:`utm.monitor.history`).

        Only pairs that alignment could bring under a threshold (unaligned ``||e_o||`` below
        ``reach_m``) or that are open are looked up; the others stay clear either way.
        """
        tracks, params = self.tracks, self.params
        has_l = params.is_uav[own] & params.complete[own]
        inv_l = np.where(has_l, 1.0 / np.where(has_l, params.values["l"][own], 1.0), 0.0)
        e0 = (tracks.pos[own] - obs_pos) + (tracks.vel[own] - obs_vel) * inv_l[:, None]
        need = np.einsum("ij,ij->i", e0, e0) < reach_m * reach_m
        if self.states.key.size:
            need |= np.isin(pair_key(own, obs), self.states.key)
        idx = np.flatnonzero(need)
        if idx.size == 0:
            return obs_pos, obs_vel, obs_send
        found, h_pos, h_vel, h_send = self.history.as_of(obs[idx], tracks.send_ns[own[idx]])
        hit = idx[found]
        obs_pos, obs_vel, obs_send = obs_pos.copy(), obs_vel.copy(), obs_send.copy()
        obs_pos[hit], obs_vel[hit], obs_send[hit] = h_pos[found], h_vel[found], h_send[found]
        return obs_pos, obs_vel, obs_send

    # -- alert construction -----------------------------------------------------------------

    def age_s(self, row: int, now_ns: int) -> float | None:
        if not self.tracks.has_state[row]:
            return None
        return (now_ns - int(self.tracks.send_ns[row])) * 1e-9

    def _why_unjudged(self, own: int, obs: int, cert: int = -1) -> str:
        p = self.params
        ids = self.tracks.ids
        for row, role in ((own, "ownship"), (obs, "obstacle")):
            if not p.registered[row]:
                return f"{role} {ids[row]} is not registered"
        for row, role in ((own, "ownship"), (obs, "obstacle")):
            if not p.complete[row]:
                return f"{role} {ids[row]} has incomplete parameters"
        if cert >= 0:
            return "the certificate in force lacks the held-age threshold's inputs (S, b, b_o, v_m, v_o)"
        return "no certificate in force for this pair (none issued, expired or revoked)"

    def pair_alert(
        self, ev: PairEvaluation, k: int, kind: str, now_ns: int, detail: str, extra: str = ""
    ) -> AlertEvent:
        """Alert of kind ``kind`` for evaluated pair ``k`` with its current values."""
        own, obs = int(ev.own[k]), int(ev.obs[k])
        ids = self.tracks.ids
        cert = int(ev.cert[k])
        radius = float(ev.radius[k])
        r_s = float(ev.r_s[k])
        rec = self.certs.records[cert] if cert >= 0 else None
        return AlertEvent(
            alert_id=alert_id(kind, ids[own], ids[obs], now_ns, extra),
            kind=kind,
            ownship_id=ids[own],
            obstacle_id=ids[obs],
            e_o_norm=float(ev.e_norm[k]),
            radius=radius if np.isfinite(radius) else None,
            r_s=r_s if np.isfinite(r_s) else None,
            certificate_id=rec.certificate_id if rec is not None else None,
            ownship_data_age_s=self.age_s(own, now_ns),
            obstacle_data_age_s=(now_ns - int(ev.obs_send_ns[k])) * 1e-9
            if ev.obs_send_ns[k]
            else self.age_s(obs, now_ns),
            eval_time_ns=now_ns,
            detail=detail,
            uncertainty_policy=rec.uncertainty_policy if rec is not None else None,
        )

    def _transition_alert(self, ev: PairEvaluation, k: int, old: int, new: int, now_ns: int) -> AlertEvent:
        if new == UNCERTIFIED:
            detail = self._why_unjudged(int(ev.own[k]), int(ev.obs[k]), int(ev.cert[k]))
            detail += f"; distance below {self.config.uncertified_proximity_m:g} m"
        elif new == CLEAR:
            detail = f"{KIND_NAMES[old]} ended"
        else:
            detail = f"was {KIND_NAMES[old]}"
            if self.config.threshold == "held_age":
                detail += "; held-age threshold (Theorem A')"
            if self.config.policy == "recompute":
                detail += "; radius recomputed from current registry inputs"
        return self.pair_alert(ev, k, KIND_NAMES[new], now_ns, detail)

    def _expired_alert(self, key: int, old: int, now_ns: int) -> AlertEvent:
        own, obs = key >> 32, key & int(_LOW)
        ids = self.tracks.ids
        if bool(possible_ownship(self.params, np.asarray([own], dtype=np.intp))[0]):
            why = f"a track expired (silent > {self.config.track_expiry_s:g} s)"
        else:
            why = f"{ids[own]} is registered as a non-cooperative obstacle, not an ownship"
        return AlertEvent(
            alert_id=alert_id("clear", ids[own], ids[obs], now_ns),
            kind="clear",
            ownship_id=ids[own],
            obstacle_id=ids[obs],
            e_o_norm=None,
            radius=None,
            r_s=None,
            certificate_id=None,
            ownship_data_age_s=self.age_s(own, now_ns),
            obstacle_data_age_s=self.age_s(obs, now_ns),
            eval_time_ns=now_ns,
            detail=f"{KIND_NAMES[old]} ended: {why}",
        )

    def open_conflicts(self) -> list[AlertEvent]:
        """Every non-clear directed pair with its values at the last evaluation (sorted by pair)."""
        ev, now = self._last_eval, self._last_eval_ns
        out: list[AlertEvent] = []
        if len(ev) == 0:
            return out
        keys = self.states.key
        pos = np.minimum(np.searchsorted(ev.key, keys), len(ev) - 1)
        for i, p in enumerate(pos.tolist()):
            if ev.key[p] != keys[i]:
                continue
            state, since = int(self.states.state[i]), int(self.states.since_ns[i])
            out.append(self.pair_alert(ev, p, KIND_NAMES[state], now, f"open since {since} ns", extra=str(since)))
        return out

    # -- links ------------------------------------------------------------------------------

    def check_links(self, now_ns: int) -> LinkCheck:
        """Link statistics of every broadcaster and assumption alerts for the certificates relying on them."""
        self._refresh_certs()
        return self.linkcheck.check(now_ns)
