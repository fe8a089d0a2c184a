"""Fly ``M`` two-body encounters at once with sim_agents' vectorised parts.

Encounter ``m`` has an ownship (vehicle ``2m``) and an obstacle (vehicle
``2m + 1``); the ``2M`` vehicles are flown as one fleet with
:func:`sim_agents.dynamics.propagate` (exact ZOH), the Lemma 1 controller
:func:`sim_agents.controller.command`, :mod:`sim_agents.noise` generators
and one :class:`sim_agents.link.BroadcastLink` (loss drawn per packet,
delay line, hold-last-value).  Pairs never cross encounters.  This is the
engine of :mod:`sim_agents.engine` specialised to many independent
two-body problems (that engine records every pair of one scenario; here
only running minima are kept, so memory is ``O(M)``).

Obstacle behaviours (``behaviour``):

- ``STRAIGHT``: constant velocity ``v0`` (a non-cooperative aircraft or balloon);
- ``PURSUIT``: a UAV with its own ``l_o`` and ``v_m,o`` that commands
  ``v_m,o`` toward the ownship's *true* filtered position (Remark 4's chaser,
  omniscient);
- ``COOPERATIVE``: a UAV with the same controller, avoiding the ownship with
  its own certified radius (Remark 6).

Each step (``t = k h``): noise advances (adversarial generators are steered
by the encounter's own ``e_o``), every scheduled vehicle broadcasts
``(p + eps, v)``, due packets are delivered and held, each ownship forms
``e_o = xi_hat - xi_hat_o`` with its own ``l`` and commands; the minima of
``||p - p_o|| - (r_m + r_o)`` and ``||e_o|| - (r_s + r_o)`` are updated.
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
from sim_agents.noise import NoiseGenerator, make_noise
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

IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class EncounterSet:
    """``M`` encounters; arrays ``(M, 2)`` are ``[ownship, obstacle]``, ``(M, 2, 3)`` add ENU axes.

    ``R`` is ``r_s + r_o`` of the two directed pairs: ``R[:, 0]`` for the
    ownship against the obstacle, ``R[:, 1]`` for the obstacle against the
    ownship (used only by cooperative obstacles).  ``r_s`` is the certified
    radius of the ownship's pair (for reporting).  Link fields are per
    broadcaster: ``period``/``phase``/``delay`` in steps of ``h``, injected
    loss ``theta``, and the declared bounds ``tau_dm`` (s), ``theta_m`` the
    radii were certified with.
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

    def __post_init__(self) -> None:
        m = self.behaviour.shape[0]
        for name in ("p0", "v0", "goal"):
            if getattr(self, name).shape != (m, 2, 3):
                raise DomainError(name, f"must have shape ({m}, 2, 3)")
        for name in ("l", "v_m", "radius", "b", "v_b", "period", "phase", "delay", "theta", "tau_dm", "theta_m", "R"):
            if getattr(self, name).shape != (m, 2):
                raise DomainError(name, f"must have shape ({m}, 2)")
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

    def refined(self, factor: int) -> EncounterSet:
        """The same encounters on a step ``h / factor``: schedules, delays and phases in steps scale by ``factor``.

        Flying the *whole* set refined keeps the loss realisation (one draw per
        packet, same packets in the same order) and the rotating and adversarial
        noise (deterministic given their start); a random walk draws per step
        and so changes.
        """
        if factor < 1:
            raise DomainError("factor", f"must be an integer >= 1, got {factor!r}")
        return replace(
            self,
            period=self.period * factor,
            phase=self.phase * factor,
            delay=self.delay * factor,
            h=self.h / factor,
        )

    def with_radius_scale(self, fraction: float) -> EncounterSet:
        """The same encounters flown with ``r_s`` scaled by ``fraction`` (both directions)."""
        if fraction == 1.0:
            return self  # bit for bit the certified radii
        r_o = self.radius[:, ::-1]  # obstacle radius of each directed pair
        return replace(self, R=(self.R - r_o) * fraction + r_o)


@dataclass(frozen=True)
class BatchOutcome:
    """Per encounter ``(M,)``: minima over the flight and first times (s, NaN = never).

    ``premise`` is ``||e_o(0)|| >= r_s + r_o`` (the theorems' initial
    condition) for the ownship's pair (and the reverse pair if cooperative).
    ``min_true`` is ``min_t ||p - p_o|| - (r_m + r_o)`` (< 0: collision),
    ``min_e`` the same for ``||e_o|| - (r_s + r_o)`` of the ownship's pair and
    ``min_e_rev`` of the reverse pair (NaN unless cooperative).
    ``max_age`` is the largest age (s) of the obstacle's held packet the
    ownship used (delay plus waiting plus loss streaks).
    """

    premise: npt.NDArray[np.bool_]
    min_true: FloatArray
    min_e: FloatArray
    min_e_rev: FloatArray
    t_collision: FloatArray
    t_violation: FloatArray
    min_distance: FloatArray
    max_age: FloatArray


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


def fly(enc: EncounterSet) -> BatchOutcome:
    """Fly every encounter of ``enc`` (see the module docstring) and return the per-encounter minima."""
    M, h = enc.M, enc.h
    N = 2 * M
    own = np.arange(0, N, 2, dtype=np.intp)
    obs = own + 1
    pursuit = enc.behaviour == PURSUIT
    straight = np.repeat(enc.behaviour, 2) == STRAIGHT
    straight[own] = False
    rng_noise, rng_loss = np.random.default_rng(enc.seed).spawn(2)
    tick_ns = round(h * 1e9)
    link = BroadcastLink(
        period_ticks=enc.period.ravel(),
        phase_ticks=enc.phase.ravel(),
        delay_ns=enc.delay.ravel() * tick_ns,
        theta=enc.theta.ravel(),
        tick_ns=tick_ns,
        rng=rng_loss,
    )
    groups = _noise_groups(enc, rng_noise)
    l, v_m = enc.l.ravel(), enc.v_m.ravel()
    l_pair = enc.l[:, 0]  # the ownship builds the obstacle's xi with its own l
    p0, v0, goal = enc.p0.reshape(N, 3), enc.v0.reshape(N, 3), enc.goal.reshape(N, 3)
    rm_ro = enc.radius.sum(axis=1)
    # Directed pairs the controllers use: every ownship; cooperative obstacles against their ownship.
    c_own = np.concatenate([own, obs[enc.behaviour == COOPERATIVE]])
    c_obs = np.concatenate([obs, own[enc.behaviour == COOPERATIVE]])
    c_R = np.concatenate([enc.R[:, 0], enc.R[enc.behaviour == COOPERATIVE, 1]])
    gains = ControllerGains(k_p=1.0, band=3.0, k_t=0.25)
    k0 = -int(enc.delay.max() + 20 * enc.period.max())
    K = round(enc.duration / h)
    p, v = p0.copy(), v0.copy()
    eps = np.zeros((N, 3))
    min_true = np.full(M, np.inf)
    min_e = np.full(M, np.inf)
    min_e_rev = np.full(M, np.inf)
    min_dist = np.full(M, np.inf)
    t_col = np.full(M, np.nan)
    t_vio = np.full(M, np.nan)
    premise = np.ones(M, dtype=bool)
    max_age_ns = np.zeros(M, dtype=np.int64)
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
        if k < 0:
            continue
        # 4. estimates, commands
        xi_hat = filtered_position(p, v, l) + eps
        held_c = link.held_p[c_obs] + link.held_v[c_obs] / l[c_own, None]
        v_c = command(xi_hat, goal, v_m, c_own, xi_hat[c_own] - held_c, c_R, gains)
        v_c[straight] = v0[straight]
        if pursuit.any():
            io, ib = own[pursuit], obs[pursuit]
            lo = l[io]  # close the gap the ownship measures: xi's built with the ownship's l
            chase = filtered_position(p[io], v[io], lo) - filtered_position(p[ib], v[ib], lo)
            v_c[ib] = saturate(chase * 1e6, v_m[ib])
        # 5. record minima
        d_true = norm(p[own] - p[obs])
        e_o = norm(xi_hat[own] - held_c[:M])
        m_true, m_e = d_true - rm_ro, e_o - enc.R[:, 0]
        t = k * h
        t_col[np.isnan(t_col) & (m_true < 0)] = t
        t_vio[np.isnan(t_vio) & (m_e < 0)] = t
        if k == 0:
            premise &= m_e >= 0
        np.minimum(min_true, m_true, out=min_true)
        np.minimum(min_e, m_e, out=min_e)
        np.minimum(min_dist, d_true, out=min_dist)
        np.maximum(max_age_ns, k * tick_ns - link.held_send_ns[obs], out=max_age_ns)
        if c_own.size > M:
            ci = np.flatnonzero(enc.behaviour == COOPERATIVE)
            e_rev = norm(xi_hat[obs[ci]] - held_c[M:]) - enc.R[ci, 1]
            if k == 0:
                premise[ci] &= e_rev >= 0
            min_e_rev[ci] = np.minimum(min_e_rev[ci], e_rev)
        if k < K:
            p, v = propagate(p, v, v_c, l, h)
    min_e_rev[enc.behaviour != COOPERATIVE] = np.nan
    return BatchOutcome(
        premise=premise,
        min_true=min_true,
        min_e=min_e,
        min_e_rev=min_e_rev,
        t_collision=t_col,
        t_violation=t_vio,
        min_distance=min_dist,
        max_age=max_age_ns / 1e9,
    )


def _held_xi(link: BroadcastLink, idx: npt.NDArray[np.intp], l_own: FloatArray) -> FloatArray:
    """Held filtered-position estimate of broadcasters ``idx`` as their ownships (``l_own``) build it."""
    return np.asarray(np.nan_to_num(link.held_p[idx] + link.held_v[idx] / l_own[:, None]), dtype=np.float64)
