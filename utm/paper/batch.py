"""Fly ``M`` two-body encounters at once with sim_agents' vectorised parts, judged by a monitor.

Encounter ``m`` has an ownship (vehicle ``2m``) and an obstacle (vehicle
``2m + 1``); the ``2M`` vehicles are flown as one fleet with
:func:`sim_agents.dynamics.propagate` (exact ZOH), the Lemma 1 controller
:func:`sim_agents.controller.command`, :mod:`sim_agents.noise` generators
and one :class:`sim_agents.link.BroadcastLink` (loss per packet, i.i.d. or
Gilbert-Elliott from :mod:`sim_agents.loss`; per-packet transport delay
uniform in ``[delay, delay + jitter]``; the receiver holds the newest
packet).  Pairs never cross encounters.  Only running minima and first
times are kept, so memory is ``O(M)``.

Obstacle behaviours (``behaviour``):

- ``STRAIGHT``: constant velocity ``v0`` (a non-cooperative aircraft or balloon);
- ``PURSUIT``: a UAV with its own ``l_o`` and ``v_m,o`` that commands
  ``v_m,o`` toward the ownship's *true* filtered position (Remark 4's chaser,
  omniscient);
- ``COOPERATIVE``: a UAV with the same controller, avoiding the ownship with
  its own radius (Remark 6).

Controller radius per directed pair: the fixed ``R`` (``r_s + r_o``), or
with ``age_aware`` set, Theorem C's ``R(t) = R0 + gain a(t)`` where ``a(t)``
is the age of the obstacle's held packet (step time minus its send time).

Each step (``t = k h``): noise advances (adversarial generators are steered
by the encounter's own ``e_o``), every scheduled vehicle broadcasts
``(p + eps, v)``, due packets are delivered and held, each ownship forms
``e_o = xi_hat - xi_hat_o`` with its own ``l`` and commands; then three
judges look at the step:

- truth: ``||p - p_o|| - (r_m + r_o)`` (< 0: collision);
- formula 1's fixed-radius check ``||e_o|| - R1`` (``R1 = r_s + r_o`` of formula 1);
- the age-aware **monitor** of Theorem A' (:func:`utm.core.monitor_threshold`):
  it holds *both* broadcasts as received over the link (the ownship's, of
  age ``a_own``, and the obstacle's, of age ``a_o``), forms
  ``e_mon = xi_hat_own,held - xi_hat_o,held`` with the ownship's ``l``, and
  alerts when ``||e_mon|| < S + b + b_o + v_m a_own + v_o a_o`` (or when
  it holds no packet yet).

Before ``t = 0`` every vehicle flies ``v0`` for ``max tau_d + 20 T_s`` so
receivers hold a delayed estimate at ``t = 0``, as the engine does.
Units: m, s, m/s.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from sim_agents.controller import ControllerGains, command
from sim_agents.dynamics import FloatArray, filtered_position, norm, propagate, saturate
from sim_agents.link import BroadcastLink
from sim_agents.loss import BernoulliLoss, GilbertElliottLoss
from sim_agents.noise import NoiseGenerator, make_noise
from utm.core import monitor_threshold, r_v, separation_core
from utm.errors import DomainError

__all__ = ["COOPERATIVE", "NOISE_CHOICES", "PURSUIT", "STRAIGHT", "BatchOutcome", "EncounterSet", "fly"]

STRAIGHT, PURSUIT, COOPERATIVE = 0, 1, 2

NOISE_CHOICES: tuple[tuple[str, tuple[tuple[str, object], ...]], ...] = (
    ("random_walk", ()),
    ("rotating", ()),
    ("adversarial", (("mode", "swing"),)),
    ("adversarial", (("mode", "away"),)),
)
"""Noise generators an encounter can draw (index = ``EncounterSet.noise``): both bodies use the same kind."""

GAINS = ControllerGains(k_p=1.0, band=3.0, k_t=0.25)
"""Controller gains of every study flight (3 m switching band)."""

PREROLL_PERIODS = 20
"""Packets of the slowest broadcaster sent before ``t = 0`` (after the longest delay)."""

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class EncounterSet:
    """``M`` encounters; arrays ``(M, 2)`` are ``[ownship, obstacle]``, ``(M, 2, 3)`` add ENU axes.

    ``R`` is the controller's ``r_s + r_o`` of the two directed pairs:
    ``R[:, 0]`` for the ownship against the obstacle, ``R[:, 1]`` for the
    obstacle against the ownship (used only by cooperative obstacles).
    ``r_s`` is the ownship pair's design radius (for reporting).  Link
    fields are per broadcaster: ``period``/``phase``/``delay``/``jitter``
    in steps of ``h``, injected loss ``theta`` (i.i.d.) or, when ``ge`` is
    set, Gilbert-Elliott loss with ``ge[..., :] = (p_gb, p_bg, loss_good,
    loss_bad)``; declared bounds ``tau_dm`` (s, transport delay) and
    ``theta_m``.

    Per directed pair (``(M, 2)``, optional): ``v_o`` the bound on the other
    body's filtered rate; ``S`` the separation core ``sqrt((r_m + r_o)^2 + r_v^2)``;
    ``R1``, ``R2`` formula 1's and formula 2's ``r_s + r_o``; ``n_max`` and
    ``a_max`` formula 2's run bound and age bound (s); ``age_aware``
    ``(M, 2, 2)`` = ``(R0, gain)`` switches the controller to Theorem C.
    """

    p0: FloatArray
    v0: FloatArray
    goal: FloatArray
    l: FloatArray
    v_m: FloatArray
    radius: FloatArray
    b: FloatArray
    v_b: FloatArray
    period: IntArray
    phase: IntArray
    delay: IntArray
    theta: FloatArray
    tau_dm: FloatArray
    theta_m: FloatArray
    behaviour: IntArray
    noise: IntArray
    R: FloatArray
    r_s: FloatArray
    h: float
    duration: float
    seed: int
    jitter: IntArray | None = None
    ge: FloatArray | None = None
    v_o: FloatArray | None = None
    S: FloatArray | None = None
    R1: FloatArray | None = None
    R2: FloatArray | None = None
    n_max: FloatArray | None = None
    a_max: FloatArray | None = None
    age_aware: FloatArray | None = None

    def __post_init__(self) -> None:
        m = self.behaviour.shape[0]
        for name in ("p0", "v0", "goal"):
            if getattr(self, name).shape != (m, 2, 3):
                raise DomainError(name, f"must have shape ({m}, 2, 3)")
        pairs = ("l", "v_m", "radius", "b", "v_b", "period", "phase", "delay", "theta", "tau_dm", "theta_m", "R")
        optional = ("jitter", "v_o", "S", "R1", "R2", "n_max", "a_max")
        for name in pairs + optional:
            value = getattr(self, name)
            if value is not None and value.shape != (m, 2):
                raise DomainError(name, f"must have shape ({m}, 2)")
        for name, tail in (("ge", 4), ("age_aware", 2)):
            value = getattr(self, name)
            if value is not None and value.shape != (m, 2, tail):
                raise DomainError(name, f"must have shape ({m}, 2, {tail})")
        if not (self.h > 0 and self.duration > 0):
            raise DomainError("h", "step and duration must be > 0")

    @property
    def M(self) -> int:  # noqa: N802 - the paper's M (number of encounters)
        """Number of encounters."""
        return int(self.behaviour.shape[0])

    @property
    def T_s(self) -> FloatArray:  # noqa: N802 - the paper's symbol
        """Broadcast interval of each vehicle (s), ``(M, 2)``."""
        return np.asarray(self.period * self.h, dtype=np.float64)

    @property
    def jitter_steps(self) -> IntArray:
        """Jitter of each broadcaster in steps (zeros when not set)."""
        return np.zeros_like(self.delay) if self.jitter is None else self.jitter

    @property
    def pair_v_o(self) -> FloatArray:
        """``v_o`` per directed pair; without it, the other body's ``v_m`` (right for straight obstacles)."""
        return self.v_m[:, ::-1] if self.v_o is None else self.v_o

    @property
    def pair_S(self) -> FloatArray:  # noqa: N802 - the paper's symbol
        """Separation core ``S`` per directed pair (m), computed from the fields when not stored."""
        if self.S is not None:
            return self.S
        return separation_core(self.radius, self.radius[:, ::-1], r_v(self.v_m, self.pair_v_o, self.l))

    @property
    def pair_R1(self) -> FloatArray:  # noqa: N802 - the paper's symbol
        """Formula 1's ``r_s + r_o`` per directed pair (the controller's ``R`` when not stored)."""
        return self.R if self.R1 is None else self.R1

    def refined(self, factor: int) -> EncounterSet:
        """The same encounters on a step ``h / factor``: schedules, delays and phases in steps scale by ``factor``."""
        if factor < 1:
            raise DomainError("factor", f"must be an integer >= 1, got {factor!r}")
        return replace(
            self,
            period=self.period * factor,
            phase=self.phase * factor,
            delay=self.delay * factor,
            jitter=None if self.jitter is None else self.jitter * factor,
            h=self.h / factor,
        )


@dataclass(frozen=True)
class BatchOutcome:
    """Per encounter ``(M,)``: minima over the flight and first times (s, NaN = never).

    ``premise`` is ``||e_o(0)|| >= R(0)`` (the theorems' initial condition)
    for the ownship's pair (and the reverse pair if cooperative).
    ``min_true`` is ``min_t ||p - p_o|| - (r_m + r_o)`` (< 0: collision),
    ``min_e`` the same for ``||e_o|| - R(t)`` (controller radius) of the
    ownship's pair and ``min_e_rev`` of the reverse pair (NaN unless
    cooperative); ``min_e1`` for formula 1's check ``||e_o|| - R1``;
    ``min_mon`` for the monitor's ``||e_mon|| - threshold``.
    ``t_alert`` / ``t_f1`` are the first steps the monitor / formula 1's
    check flagged.  ``max_age`` is the largest age (s) of the obstacle's held
    packet the ownship used; ``run_max`` the obstacle's longest run of lost
    packets that was under way at some step ``t >= -tau_dm`` (an earlier run
    ended with a packet that arrived before ``t = 0``, so it cannot age what
    is held during the flight).
    """

    premise: npt.NDArray[np.bool_]
    min_true: FloatArray
    min_e: FloatArray
    min_e_rev: FloatArray
    min_e1: FloatArray
    min_mon: FloatArray
    t_collision: FloatArray
    t_violation: FloatArray
    t_f1: FloatArray
    t_alert: FloatArray
    min_distance: FloatArray
    max_age: FloatArray
    run_max: IntArray


def _noise_groups(enc: EncounterSet, rng: np.random.Generator) -> list[tuple[npt.NDArray[np.intp], NoiseGenerator]]:
    kind = np.repeat(enc.noise, 2)
    b, v_b = enc.b.ravel(), enc.v_b.ravel()
    streams = rng.spawn(len(NOISE_CHOICES))
    groups = []
    for code, ((model, options), stream) in enumerate(zip(NOISE_CHOICES, streams, strict=True)):
        idx = np.flatnonzero(kind == code).astype(np.intp)
        if idx.size:
            groups.append((idx, make_noise(model, b[idx], v_b[idx], stream, **dict(options))))
    return groups


def _link(enc: EncounterSet, rng_loss: np.random.Generator, rng_jitter: np.random.Generator) -> BroadcastLink:
    tick_ns = round(enc.h * 1e9)
    if enc.ge is None:
        loss: BernoulliLoss | GilbertElliottLoss = BernoulliLoss(enc.theta.ravel())
    else:
        g = enc.ge.reshape(-1, 4)
        loss = GilbertElliottLoss(p_gb=g[:, 0], p_bg=g[:, 1], loss_good=g[:, 2], loss_bad=g[:, 3])
    return BroadcastLink(
        period_ticks=enc.period.ravel(),
        phase_ticks=enc.phase.ravel(),
        delay_ns=enc.delay.ravel() * tick_ns,
        theta=enc.theta.ravel(),
        tick_ns=tick_ns,
        rng=rng_loss,
        jitter_ns=enc.jitter_steps.ravel() * tick_ns,
        jitter_rng=rng_jitter,
        loss=loss,
    )


def fly(enc: EncounterSet) -> BatchOutcome:
    """Fly every encounter of ``enc`` (see the module docstring) and return the per-encounter minima."""
    M, h = enc.M, enc.h
    N = 2 * M
    own = np.arange(0, N, 2, dtype=np.intp)
    obs = own + 1
    coop = np.flatnonzero(enc.behaviour == COOPERATIVE)
    pursuit = enc.behaviour == PURSUIT
    straight = np.repeat(enc.behaviour, 2) == STRAIGHT
    straight[own] = False
    rng_noise, rng_loss, rng_jitter = np.random.default_rng(enc.seed).spawn(3)
    link = _link(enc, rng_loss, rng_jitter)
    tick_ns = link.tick_ns
    groups = _noise_groups(enc, rng_noise)
    l, v_m = enc.l.ravel(), enc.v_m.ravel()
    l_pair = enc.l[:, 0]  # the ownship builds the obstacle's xi with its own l
    p0, v0, goal = enc.p0.reshape(N, 3), enc.v0.reshape(N, 3), enc.goal.reshape(N, 3)
    rm_ro = enc.radius.sum(axis=1)
    # Directed pairs the controllers use: every ownship; cooperative obstacles against their ownship.
    c_own = np.concatenate([own, obs[coop]])
    c_obs = np.concatenate([obs, own[coop]])
    pair = np.concatenate([np.zeros(M, np.intp), np.ones(coop.size, np.intp)])
    enc_of = np.concatenate([np.arange(M), coop])
    if enc.age_aware is None:
        c_R0, c_gain = enc.R[enc_of, pair], np.zeros(enc_of.size)
    else:
        c_R0, c_gain = enc.age_aware[enc_of, pair, 0], enc.age_aware[enc_of, pair, 1]
    R1 = enc.pair_R1[:, 0]
    S, v_o = enc.pair_S[:, 0], enc.pair_v_o[:, 0]
    b_own, b_obs = enc.b[:, 0], enc.b[:, 1]
    d_obs = link.max_delay_ticks[obs]
    k0 = -int(link.max_delay_ticks.max() + PREROLL_PERIODS * enc.period.max())
    K = round(enc.duration / h)
    p, v = p0.copy(), v0.copy()
    eps = np.zeros((N, 3))
    inf = np.full(M, np.inf)
    min_true, min_e, min_e_rev, min_e1, min_mon, min_dist = (inf.copy() for _ in range(6))
    t_col, t_vio, t_f1, t_alert = (np.full(M, np.nan) for _ in range(4))
    premise = np.ones(M, dtype=bool)
    max_age_ns = np.zeros(M, dtype=np.int64)
    run_fl = np.zeros(M, dtype=np.int64)
    for k in range(k0, K + 1):
        if k <= 0:
            p, v = p0 + v0 * (k * h), v0.copy()
        # 1. noise (adversaries steered by the ownship pair's e_o of the previous step)
        if k == k0:
            for idx, gen in groups:
                eps[idx] = gen.start()
        else:
            e_prev = filtered_position(p[own], v[own], l_pair) + eps[own] - _held_xi(link, obs, l_pair)
            d_prev = norm(e_prev)
            u = np.divide(e_prev, d_prev[:, None], out=np.zeros_like(e_prev), where=d_prev[:, None] > 0)
            u[~link.received[obs]] = 0.0
            toward = np.empty((N, 3))
            toward[own], toward[obs] = -u, u
            margin = np.repeat(np.where(link.received[obs], d_prev - enc.R[:, 0], np.inf), 2)
            for idx, gen in groups:
                eps[idx] = gen.advance(h, toward[idx], margin[idx])
        # 2-3. broadcast, deliver, hold
        link.send(k, p + eps, v)
        link.deliver(k)
        if k >= -d_obs.max():  # a run ended before -tau_dm cannot age what is held at t >= 0
            np.maximum(run_fl, np.where(k >= -d_obs, link.run_now[obs], 0), out=run_fl)
        if k < 0:
            continue
        # 4. estimates, commands (controller radius fixed or Theorem C's R(t) = R0 + gain a(t))
        now_ns = k * tick_ns
        age = (now_ns - link.held_send_ns) / 1e9  # (N,) age of each broadcaster's held packet
        xi_hat = filtered_position(p, v, l) + eps
        known = link.received[c_obs]  # before the first packet the controller cannot see the obstacle
        held_c = link.held_p[c_obs] + link.held_v[c_obs] / l[c_own, None]
        e_c = np.where(known[:, None], xi_hat[c_own] - np.nan_to_num(held_c), 1.0)
        c_R = np.where(known, c_R0 + c_gain * age[c_obs], -np.inf)  # R = -inf: weight 0, pair ignored
        v_c = command(xi_hat, goal, v_m, c_own, e_c, c_R, GAINS)
        v_c[straight] = v0[straight]
        if pursuit.any():
            io, ib = own[pursuit], obs[pursuit]
            lo = l[io]  # close the gap the ownship measures: xi's built with the ownship's l
            chase = filtered_position(p[io], v[io], lo) - filtered_position(p[ib], v[ib], lo)
            v_c[ib] = saturate(chase * 1e6, v_m[ib])
        # 5. judges: truth, formula 1's fixed-radius check, the age-aware monitor (both held broadcasts)
        d_true = norm(p[own] - p[obs])
        e_o = np.where(known[:M], norm(e_c[:M]), np.inf)
        m_true, m_e, m_e1 = d_true - rm_ro, np.where(known[:M], e_o - c_R[:M], np.inf), e_o - R1
        e_mon = norm(_held_xi(link, own, l_pair) - _held_xi(link, obs, l_pair))
        thr = monitor_threshold(S, b_own, b_obs, enc.v_m[:, 0], age[own], v_o, age[obs])
        held_both = link.received[own] & link.received[obs]
        m_mon = np.where(held_both, e_mon - thr, -np.inf)  # no packet held: the monitor cannot clear the pair
        t = k * h
        t_col[np.isnan(t_col) & (m_true < 0)] = t
        t_vio[np.isnan(t_vio) & (m_e < 0)] = t
        t_f1[np.isnan(t_f1) & (m_e1 < 0)] = t
        t_alert[np.isnan(t_alert) & (m_mon < 0)] = t
        if k == 0:
            premise &= known[:M] & (m_e >= 0)
        for acc, x in ((min_true, m_true), (min_e, m_e), (min_e1, m_e1), (min_mon, m_mon), (min_dist, d_true)):
            np.minimum(acc, x, out=acc)
        np.maximum(max_age_ns, now_ns - link.held_send_ns[obs], out=max_age_ns)
        if coop.size:
            e_rev = np.where(known[M:], norm(e_c[M:]) - c_R[M:], np.inf)
            if k == 0:
                premise[coop] &= known[M:] & (e_rev >= 0)
            min_e_rev[coop] = np.minimum(min_e_rev[coop], e_rev)
        if k < K:
            p, v = propagate(p, v, v_c, l, h)
    min_e_rev[enc.behaviour != COOPERATIVE] = np.nan
    return BatchOutcome(
        premise=premise,
        min_true=min_true,
        min_e=min_e,
        min_e_rev=min_e_rev,
        min_e1=min_e1,
        min_mon=min_mon,
        t_collision=t_col,
        t_violation=t_vio,
        t_f1=t_f1,
        t_alert=t_alert,
        min_distance=min_dist,
        max_age=max_age_ns / 1e9,
        run_max=run_fl,
    )


def _held_xi(link: BroadcastLink, idx: npt.NDArray[np.intp], l_own: FloatArray) -> FloatArray:
    """Held filtered-position estimate of broadcasters ``idx`` as their ownships (``l_own``) build it."""
    return np.asarray(np.nan_to_num(link.held_p[idx] + link.held_v[idx] / l_own[:, None]), dtype=np.float64)
