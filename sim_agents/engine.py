"""Deterministic fixed-step simulation of a scenario (no I/O).

Each step ``k`` (``t = k h``, integer nanoseconds underneath):

1. navigation noise ``eps`` advances (Assumption 1; the adversarial model
   is steered toward the nearest other vehicle's true position — nature is
   omniscient, the vehicles are not);
2. every scheduled broadcaster sends ``(p + eps, v)`` into the link: loss
   drawn once per packet (Bernoulli or Gilbert-Elliott, :mod:`sim_agents.loss`),
   delay line of ``tau_d`` plus per-packet jitter (:mod:`sim_agents.link`);
3. packets due now are delivered and the newest is held (hold-last-value, Remark 2);
4. each controlled vehicle forms ``xi_hat = p + v / l + eps`` (its own
   estimate) and ``xi_hat_o = p_hat_o + v_o / l`` from each obstacle's *held*
   packet, and runs :func:`sim_agents.controller.command` on
   ``e_o = xi_hat - xi_hat_o`` (eq. eo1); constant-velocity obstacles keep
   ``v0``;
5. the step is recorded; the dynamics advance exactly (ZOH,
   :func:`sim_agents.dynamics.propagate`).

Broadcast noise is on the position only (velocity is sent exact), so the
filtered-position error a receiver sees is ``eps`` whatever its own ``l``:
``b_o = b`` and ``v_bo = v_b`` of the broadcaster, as :mod:`sim_agents.radii`
certifies.

Before ``t = 0`` the engine runs a pre-history of ``max (tau_d + jitter) + 20 T_s``
during which every vehicle flies its initial velocity and broadcasts, so at
``t = 0`` receivers already hold a delayed estimate (the paper's
``xi_bar_o(0) = xi_o(-tau_d)``) instead of nothing.  Pre-history packets are
in the packet log with negative send times; they are not recorded steps.

Same scenario and seed give bit-identical output: every random draw comes
from streams spawned from the scenario seed (noise per model group, loss, jitter).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from sim_agents.controller import command
from sim_agents.dynamics import FloatArray, norm, propagate
from sim_agents.link import BroadcastLink, Packets
from sim_agents.loss import GilbertElliottLoss, LossModel
from sim_agents.noise import NoiseGenerator, make_noise
from sim_agents.radii import FleetArrays, RadiusTable
from sim_agents.result import PairLog, SimResult
from sim_agents.spec import ScenarioSpec
from utm.errors import DomainError

__all__ = ["DENSE_PAIRS_MAX", "Engine", "StepOutput"]

DENSE_PAIRS_MAX = 200
"""Up to this many vehicles every directed pair is evaluated each step (and can be recorded);
above, candidate pairs come from a k-d tree of the held estimates."""

PREHISTORY_PERIODS = 20


@dataclass(frozen=True)
class StepOutput:
    """One step as a publisher needs it: packets sent and delivered, and the truth (views; copy to keep)."""

    k: int
    t_ns: int
    sent: Packets
    delivered: Packets
    p: FloatArray
    v: FloatArray


def _ns(name: str, seconds: float) -> int:
    ns = round(seconds * 1e9)
    if abs(ns / 1e9 - seconds) > 1e-12 * max(1.0, abs(seconds)):
        raise DomainError(name, f"{seconds} s is not a whole number of nanoseconds")
    return ns


def _loss_model(spec: ScenarioSpec) -> LossModel | None:
    """The link's loss model: ``None`` (Bernoulli ``theta``, the link's default) unless a vehicle is bursty.

    One Gilbert-Elliott model then serves the whole fleet, Bernoulli links as
    channels that never leave good (same law, other draws).
    """
    if all(v.link.loss == "bernoulli" for v in spec.vehicles):
        return None
    p_gb, p_bg, loss_good, loss_bad = zip(*(v.link.gilbert_elliott for v in spec.vehicles), strict=True)
    return GilbertElliottLoss(p_gb, p_bg, loss_good, loss_bad)


class Engine:
    """Fly ``spec`` (see the module docstring).  ``radii`` overrides the certified table (e.g. smaller radii).

    Use :meth:`run` for a recorded result (fleets up to :data:`DENSE_PAIRS_MAX`)
    or :meth:`stream` for step outputs without recording (any size).
    """

    def __init__(self, spec: ScenarioSpec, *, radii: RadiusTable | None = None) -> None:
        self.spec = spec
        self.fleet = FleetArrays.from_spec(spec)
        self.radii = RadiusTable(spec, self.fleet) if radii is None else radii
        vs = spec.vehicles
        n = len(vs)
        self.n = n
        self.h = spec.step
        self.tick_ns = _ns("step", spec.step)
        self.K = spec.n_steps
        # spawn(3)'s first two children are spawn(2)'s: adding the jitter stream kept every old realisation.
        noise_seed, loss_seed, jitter_seed = np.random.SeedSequence(spec.seed).spawn(3)
        self.period = np.array([round(v.link.T_s / spec.step) for v in vs], dtype=np.int64)
        phase = np.array([round(v.link.phase / spec.step) for v in vs], dtype=np.int64)
        delay_ns = np.array([round(v.link.tau_d * 1e9) for v in vs], dtype=np.int64)
        self.link = BroadcastLink(
            period_ticks=self.period,
            phase_ticks=phase,
            delay_ns=delay_ns,
            theta=[v.link.theta for v in vs],
            tick_ns=self.tick_ns,
            rng=np.random.default_rng(loss_seed),
            jitter_ns=[_ns(f"{v.id}.link.jitter", v.link.jitter) for v in vs],
            jitter_rng=np.random.default_rng(jitter_seed),
            loss=_loss_model(spec),
        )
        self.k0 = -int(self.link.max_delay_ticks.max(initial=0) + PREHISTORY_PERIODS * self.period.max(initial=1))
        self.p0 = np.array([v.p0 for v in vs], dtype=np.float64)
        self.v0 = np.array([v.v0 for v in vs], dtype=np.float64)
        self.goal = np.array([v.target for v in vs], dtype=np.float64)
        self.l = self.fleet.l
        self.v_m = self.fleet.v_m
        self.controlled = self.fleet.controlled
        self._ctrl_idx = np.flatnonzero(self.controlled)
        # Noise: one generator per (model, options) group, each with its own stream.
        groups: dict[tuple[str, tuple[tuple[str, object], ...]], list[int]] = {}
        for i, v in enumerate(vs):
            groups.setdefault((v.noise.model, v.noise.options), []).append(i)
        streams = noise_seed.spawn(len(groups))
        self._noise: list[tuple[npt.NDArray[np.intp], NoiseGenerator]] = []
        for (model, options), stream in zip(sorted(groups, key=repr), streams, strict=True):
            idx = np.array(groups[(model, options)], dtype=np.intp)
            gen = make_noise(
                model,
                [vs[i].noise.b for i in idx],
                [vs[i].noise.v_b for i in idx],
                np.random.default_rng(stream),
                **dict(options),
            )
            self._noise.append((idx, gen))
        self.dense = n <= DENSE_PAIRS_MAX
        if self.dense:  # every directed pair with a controlled ownship: evaluated and recorded each step
            own_grid, obs_grid = np.meshgrid(self._ctrl_idx, np.arange(n), indexing="ij")
            own, obs = own_grid.ravel(), obs_grid.ravel()
            keep = own != obs
            self.pair_own, self.pair_obs = own[keep].astype(np.intp), obs[keep].astype(np.intp)
        else:  # a swarm: candidate pairs come from the k-d tree each step
            self.pair_own = self.pair_obs = np.zeros(0, dtype=np.intp)
        self.pair_avoided = self.fleet.avoids(self.pair_own, self.pair_obs)
        self.pair_R = self.radii.r_s_plus_r_o(self.pair_own, self.pair_obs)
        self.pair_rm = self.radii.r_m_plus_r_o(self.pair_own, self.pair_obs)
        l_spread = float(self.l.max() ** -1 - self.l.min() ** -1) if n else 0.0
        self._search = (
            self.radii.max_r_s_plus_r_o()
            + spec.controller.band
            + abs(l_spread) * float(max(self.v_m.max(initial=0.0), np.linalg.norm(self.v0, axis=1).max(initial=0.0)))
        )

    # -- per-step pieces -------------------------------------------------

    def _noise_step(self, first: bool, p: FloatArray, v: FloatArray, eps_prev: FloatArray) -> FloatArray:
        eps = np.zeros((self.n, 3))
        adversary: tuple[FloatArray, FloatArray] | None = None
        for idx, gen in self._noise:
            if first:
                eps[idx] = gen.start()
                continue
            toward = margin = None
            if gen.needs_direction:
                if adversary is None:
                    adversary = self._adversary_inputs(p, v, eps_prev)
                toward, margin = adversary[0][idx], adversary[1][idx]
            eps[idx] = gen.advance(self.h, toward, margin)
        return eps

    def _adversary_inputs(self, p: FloatArray, v: FloatArray, eps: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per vehicle: the unit direction that shrinks its most critical ``||e_o||`` fastest, and that margin.

        The most critical pair of vehicle ``i`` is the avoided pair, with ``i``
        as ownship or as obstacle, of smallest ``||e_o|| - (r_s + r_o)``;
        the ownship's noise should move along ``-e_o`` and the obstacle's
        broadcast noise along ``+e_o``.  Vehicles without such a pair get the
        direction to the nearest other vehicle's true position and margin
        ``+inf`` (clear); in a swarm above :data:`DENSE_PAIRS_MAX` every
        vehicle gets that direction with margin ``-inf`` (always close).
        """
        toward = self._nearest_direction(p, np.arange(self.n))
        margin = np.full(self.n, -np.inf)
        if not self.dense:
            return toward, margin
        sel = self.pair_avoided & self.link.received[self.pair_obs]
        own, obs, R = self.pair_own[sel], self.pair_obs[sel], self.pair_R[sel]
        if own.size == 0:
            return toward, margin
        l_own = self.l[own, None]
        e = (p[own] + v[own] / l_own + eps[own]) - (self.link.held_p[obs] + self.link.held_v[obs] / l_own)
        d = norm(e)
        u = np.divide(e, d[:, None], out=np.zeros_like(e), where=d[:, None] > 0)
        who = np.concatenate([own, obs])
        m = np.concatenate([d - R, d - R])
        direction = np.concatenate([-u, u])
        order = np.lexsort((m, who))  # by vehicle, then by margin
        who_sorted = who[order]
        first = np.ones(order.size, dtype=bool)
        first[1:] = who_sorted[1:] != who_sorted[:-1]
        pick = order[first]
        margin[who[pick]] = m[pick]
        toward[who[pick]] = direction[pick]
        margin[~np.isin(np.arange(self.n), who)] = np.inf
        return toward, margin

    def _nearest_direction(self, p: FloatArray, idx: npt.NDArray[np.intp]) -> FloatArray:
        if self.n < 2:
            return np.zeros((idx.size, 3))
        _, nn = cKDTree(p).query(p[idx], k=2)
        d = p[nn[:, 1]] - p[idx]
        length = norm(d)
        return np.asarray(np.divide(d, length[:, None], out=np.zeros_like(d), where=length[:, None] > 0))

    def _control_pairs(self, xi_hat: FloatArray) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], FloatArray]:
        received = self.link.received
        if self.dense:
            sel = self.pair_avoided & received[self.pair_obs]
            return self.pair_own[sel], self.pair_obs[sel], self.pair_R[sel]
        rx = np.flatnonzero(received)
        if rx.size == 0 or self._ctrl_idx.size == 0:
            empty = np.zeros(0, dtype=np.intp)
            return empty, empty, np.zeros(0)
        held_xi = self.link.held_p[rx] + self.link.held_v[rx] / self.l[rx, None]
        # Unbalanced, non-compact trees build several times faster and query about as fast (rebuilt every step).
        own_tree = cKDTree(xi_hat[self._ctrl_idx], balanced_tree=False, compact_nodes=False)
        held_tree = cKDTree(held_xi, balanced_tree=False, compact_nodes=False)
        hits = own_tree.sparse_distance_matrix(held_tree, self._search, output_type="ndarray")
        own = self._ctrl_idx[hits["i"]].astype(np.intp)
        obs = rx[hits["j"]].astype(np.intp)
        sel = self.fleet.avoids(own, obs)
        own, obs = own[sel], obs[sel]
        return own, obs, self.radii.r_s_plus_r_o(own, obs)

    def _commands(self, p: FloatArray, v: FloatArray, xi_hat: FloatArray) -> FloatArray:
        v_c = self.v0.copy()  # constant-velocity vehicles keep v0
        if self._ctrl_idx.size:
            own, obs, R = self._control_pairs(xi_hat)
            held = self.link.held_p[obs] + self.link.held_v[obs] / self.l[own, None]
            c = command(xi_hat, self.goal, self.v_m, own, xi_hat[own] - held, R, self.spec.controller)
            v_c[self._ctrl_idx] = c[self._ctrl_idx]
        return v_c

    # -- drivers -----------------------------------------------------------

    def stream(self) -> Iterator[StepOutput]:
        """Yield every step from the pre-history start ``k0 < 0`` to ``K`` (no recording)."""
        for out, _ in self._steps(record=None):
            yield out

    def _steps(self, record: dict[str, FloatArray] | None) -> Iterator[tuple[StepOutput, FloatArray | None]]:
        p, v = self.p0.copy(), self.v0.copy()
        eps = np.zeros((self.n, 3))
        for k in range(self.k0, self.K + 1):
            if k < 0:
                t = k * self.h
                p, v = self.p0 + self.v0 * t, self.v0.copy()
            elif k == 0:
                p, v = self.p0.copy(), self.v0.copy()
            eps = self._noise_step(k == self.k0, p, v, eps)
            sent = self.link.send(k, p + eps, v)
            delivered = self.link.deliver(k)
            v_c = None
            if k >= 0:
                xi_hat = p + v / self.l[:, None] + eps
                v_c = self._commands(p, v, xi_hat)
                if record is not None:
                    self._record(record, k, p, v, xi_hat, eps, v_c)
            yield StepOutput(k=k, t_ns=k * self.tick_ns, sent=sent, delivered=delivered, p=p, v=v), v_c
            if v_c is not None and k < self.K:
                p, v = propagate(p, v, v_c, self.l, self.h)

    def _record(
        self,
        rec: dict[str, FloatArray],
        k: int,
        p: FloatArray,
        v: FloatArray,
        xi_hat: FloatArray,
        eps: FloatArray,
        v_c: FloatArray,
    ) -> None:
        rec["p"][k], rec["v"][k], rec["xi_hat"][k], rec["eps"][k], rec["v_c"][k] = p, v, xi_hat, eps, v_c
        own, obs = self.pair_own, self.pair_obs
        l_own = self.l[own, None]
        rec["true_distance"][k] = norm(p[own] - p[obs])
        rec["xi_tilde"][k] = norm((p[own] + v[own] / l_own) - (p[obs] + v[obs] / l_own))
        held = self.link.held_p[obs] + self.link.held_v[obs] / l_own
        rec["e_o"][k] = norm(xi_hat[own] - held)  # NaN rows: nothing received yet

    def run(self) -> SimResult:
        """Fly the whole scenario and return every recorded array (:class:`~sim_agents.result.SimResult`)."""
        if not self.dense:
            raise DomainError("vehicles", f"recording is for up to {DENSE_PAIRS_MAX} vehicles; use stream()")
        steps, n, m = self.K + 1, self.n, self.pair_own.size
        rec = {name: np.zeros((steps, n, 3)) for name in ("p", "v", "xi_hat", "eps", "v_c")}
        rec.update({name: np.zeros((steps, m)) for name in ("true_distance", "xi_tilde", "e_o")})
        sent: list[Packets] = [out.sent for out, _ in self._steps(record=rec) if len(out.sent)]
        spec = self.spec
        return SimResult(
            scenario=spec.name,
            case=spec.case,
            ids=tuple(v.id for v in spec.vehicles),
            kinds=tuple(v.kind for v in spec.vehicles),
            t=np.arange(steps, dtype=np.float64) * self.h,
            p=rec["p"],
            v=rec["v"],
            xi_hat=rec["xi_hat"],
            eps=rec["eps"],
            v_c=rec["v_c"],
            packets=Packets.concatenate(sent),
            pairs=PairLog(
                own=self.pair_own,
                obs=self.pair_obs,
                avoided=self.pair_avoided,
                true_distance=rec["true_distance"],
                xi_tilde=rec["xi_tilde"],
                e_o=rec["e_o"],
                r_s_plus_r_o=self.pair_R,
                r_m_plus_r_o=self.pair_rm,
            ),
        )
