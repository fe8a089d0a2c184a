"""Random two-body encounters for the Monte Carlo study, with radii certified by :mod:`utm.core`.

Three kinds of encounter (``ARMS``):

- ``"certified"``: a non-cooperative obstacle (straight or pursuing) whose
  ``v_o`` keeps Theorem 1 condition (iii) ``v_m >= v_o + v_b + v_bo``
  (a fifth of the draws sit exactly on its boundary);
- ``"violated"``: the same, with ``v_o`` 1.1-2x over what (iii) allows;
- ``"cooperative"``: the obstacle is a UAV with the same controller
  (Remark 6), ``v_m,o`` 0.5-1.5x the ownship's, so (iii) often fails.

and two designs (``DESIGNS``) of the controller's fixed radius: formula 1
(:func:`utm.core.certify`, the paper's Theorem 2) or formula 2
(:func:`utm.core.certify_held_age`, Theorem B, ``n_max`` from
:func:`utm.core.n_max_for_risk` at ``risk_per_hour``).  Both designs use
the **same random draws**; only the radius and the start distance that
depends on it differ.  Both radii are always stored (``R1``, ``R2``).

Every draw is within the declared bounds: ``||eps|| <= b``,
``||eps'|| <= v_b`` (the generators guarantee it), per-packet loss
``theta <= theta_m``, and the **transport delay** of every packet (its
fixed delay plus its jitter, receive minus send time) ``<= tau_dm``
(:data:`utm.core.TAU_DM_MEANING`; the wait for the next packet is not part
of it).  ``l`` differs per vehicle; an obstacle UAV's ``v_o`` is
:func:`utm.core.filtered_rate_bound`.  Distances in m, times in s, speeds in m/s.

:func:`with_gilbert_elliott` turns the i.i.d. loss of a set into bursty
loss of the same mean; :func:`with_age_aware` switches the controller to
Theorem C's radius ``R(t) = S + b + b_o + (v_o + v_bo) a(t)``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sim_agents.dynamics import FloatArray
from utm.core import RadiusInputs, certify, certify_held_age, filtered_rate_bound, n_max_for_risk, separation_core
from utm.errors import DomainError
from utm.paper.batch import COOPERATIVE, NOISE_CHOICES, PURSUIT, STRAIGHT, EncounterSet

__all__ = [
    "ARMS",
    "DESIGNS",
    "GE_LOSS_BAD",
    "T_S_CHOICES",
    "sample_encounters",
    "with_age_aware",
    "with_gilbert_elliott",
]

ARMS = ("certified", "violated", "cooperative")
DESIGNS = ("formula1", "formula2")
T_S_CHOICES = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5)
"""Broadcast intervals (s), whole multiples of the default step 0.01 s."""

GE_LOSS_BAD = 0.95
"""Loss probability in the Gilbert-Elliott channel's bad state (:func:`with_gilbert_elliott`)."""


def _unit(rng: np.random.Generator, M: int, max_elev_deg: float) -> FloatArray:
    az = rng.uniform(0, 2 * np.pi, M)
    el = np.radians(rng.uniform(-max_elev_deg, max_elev_deg, M))
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)


def _perpendicular(rng: np.random.Generator, u: FloatArray) -> FloatArray:
    w = rng.standard_normal(u.shape)
    w -= np.sum(w * u, axis=1, keepdims=True) * u
    return np.asarray(w / np.linalg.norm(w, axis=1, keepdims=True), dtype=np.float64)


def _n_max(theta_m: FloatArray, T_s: FloatArray, risk: float) -> FloatArray:
    """``n_max_for_risk`` per element (cached: many draws share nothing, but the call is cheap)."""
    flat = [n_max_for_risk(float(t), float(T), risk)[0] for t, T in zip(theta_m.ravel(), T_s.ravel(), strict=True)]
    return np.asarray(flat, dtype=np.float64).reshape(theta_m.shape)


def sample_encounters(
    arm: str,
    M: int,
    seed: int,
    *,
    h: float = 0.01,
    duration: float = 40.0,
    design: str = "formula1",
    risk_per_hour: float = 1e-6,
) -> EncounterSet:
    """``M`` random encounters of kind ``arm`` flown at the ``design`` radius (module docstring); reproducible."""
    if arm not in ARMS:
        raise DomainError("arm", f"must be one of {ARMS}, got {arm!r}")
    if design not in DESIGNS:
        raise DomainError("design", f"must be one of {DESIGNS}, got {design!r}")
    if M < 1:
        raise DomainError("encounters", f"must be >= 1, got {M}")
    if any(abs(T / h - round(T / h)) > 1e-9 for T in T_S_CHOICES):
        raise DomainError("h", f"every T_s in {T_S_CHOICES} must be a whole number of steps")
    rng = np.random.default_rng([seed, ARMS.index(arm)])
    U = rng.uniform
    l = U(2.0, 6.0, (M, 2))
    v_m = np.empty((M, 2))
    v_m[:, 0] = U(4.0, 15.0, M)
    radius = np.stack([U(0.5, 5.0, M), U(0.5, 10.0, M)], axis=1)
    b = U(0.0, 3.0, (M, 2))
    v_b = U(0.0, 0.25, (M, 2)) * v_m[:, :1]
    # Link of each broadcaster: T_s, declared transport-delay bound tau_dm and theta_m; injected within them.
    T_s = rng.choice(T_S_CHOICES, (M, 2))
    period = np.rint(T_s / h).astype(np.int64)
    tau_dm_steps = np.maximum(2, np.floor(U(0.02, 1.0, (M, 2)) / h + 1e-9).astype(np.int64))
    tau_dm = tau_dm_steps * h
    jitter = np.floor(U(0.0, 0.5, (M, 2)) * tau_dm_steps).astype(np.int64)
    worst_delay = tau_dm_steps - jitter  # fixed part + jitter <= tau_dm for every packet
    delay = np.where(rng.random((M, 2)) < 0.5, worst_delay, rng.integers(1, worst_delay + 1))
    theta_m = U(0.0, 0.5, (M, 2))
    theta = np.where(rng.random((M, 2)) < 0.5, theta_m, U(0.0, 1.0, (M, 2)) * theta_m)
    phase = rng.integers(0, period)
    # Obstacle behaviour and speed.
    budget = v_m[:, 0] - v_b[:, 0] - v_b[:, 1]  # largest v_o condition (iii) allows
    if arm == "cooperative":
        behaviour = np.full(M, COOPERATIVE, dtype=np.int64)
        v_m[:, 1] = U(0.5, 1.5, M) * v_m[:, 0]
        v_o = filtered_rate_bound(v_m[:, 1], l[:, 1], l[:, 0])
    else:
        behaviour = rng.choice([STRAIGHT, PURSUIT], M).astype(np.int64)
        frac = np.where(rng.random(M) < 0.2, 1.0, U(0.3, 1.0, M)) if arm == "certified" else U(1.1, 2.0, M)
        v_o = frac * budget
        # A pursuing UAV gets the v_m,o whose filtered rate bound is v_o; a straight one flies at v_o.
        v_m[:, 1] = np.where(behaviour == PURSUIT, v_o / np.maximum(1.0, 2.0 * l[:, 1] / l[:, 0] - 1.0), v_o)
    v_o_rev = filtered_rate_bound(v_m[:, 0], l[:, 0], l[:, 1])
    v_o_pair = np.stack([v_o, v_o_rev], axis=1)  # bound on the other's filtered rate, per directed pair
    inputs = RadiusInputs(
        r_m=radius,
        l=l,
        v_m=v_m,
        b=b,
        v_b=v_b,
        r_o=radius[:, ::-1],
        v_o=v_o_pair,
        b_o=b[:, ::-1],
        v_bo=v_b[:, ::-1],
        T_s=T_s[:, ::-1],
        tau_dm=tau_dm[:, ::-1],
        theta_m=theta_m[:, ::-1],
    )
    f1 = certify(inputs)
    n_max = _n_max(theta_m[:, ::-1], T_s[:, ::-1], risk_per_hour)
    f2 = certify_held_age(inputs, n_max)
    R1, R2 = np.asarray(f1.r_s_plus_r_o), np.asarray(f2.r_s_plus_r_o)
    R = R1 if design == "formula1" else R2
    S = separation_core(radius, radius[:, ::-1], f1.r_v)
    # Geometry: ownship at the origin, the obstacle outside both spheres with room for r_v and the noise.
    p0 = np.zeros((M, 2, 3))
    v0 = np.zeros((M, 2, 3))
    goal = np.zeros((M, 2, 3))
    v0[:, 0] = _unit(rng, M, 90.0) * (U(0.0, 1.0, M) * v_m[:, 0])[:, None]
    flies = rng.random(M) < 0.5
    goal[:, 0] = np.where(flies[:, None], _unit(rng, M, 10.0) * 100.0, 0.0)
    u = _unit(rng, M, 20.0)
    D = R.max(axis=1) + f1.r_v[:, 0] + b.sum(axis=1) + U(2.0, 30.0, M)
    p0[:, 1] = u * D[:, None]
    aim = _perpendicular(rng, u) * (U(0.0, 1.0, M) * R[:, 0])[:, None]
    heading = aim - p0[:, 1]
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    speed0 = v_m[:, 1] * np.where(behaviour == COOPERATIVE, U(0.0, 1.0, M), 1.0)
    v0[:, 1] = heading * speed0[:, None]
    goal[:, 1] = p0[:, 1] + heading * (2.0 * D)[:, None]
    if arm == "cooperative":
        swap = rng.random(M) < 0.5  # head-on exchange of places: the symmetric hard case
        goal[swap, 0] = p0[swap, 1]
    noise = rng.integers(0, len(NOISE_CHOICES), M)
    return EncounterSet(
        p0=p0,
        v0=v0,
        goal=goal,
        l=l,
        v_m=v_m,
        radius=radius,
        b=b,
        v_b=v_b,
        period=period,
        phase=phase,
        delay=delay,
        theta=theta,
        tau_dm=tau_dm,
        theta_m=theta_m,
        behaviour=behaviour,
        noise=noise,
        R=R,
        r_s=np.asarray(R[:, 0] - radius[:, 1], dtype=np.float64),
        h=h,
        duration=duration,
        seed=int(np.random.SeedSequence([seed, ARMS.index(arm), 1]).generate_state(1)[0]),
        jitter=jitter,
        v_o=v_o_pair,
        R1=R1,
        R2=R2,
        S=np.asarray(S, dtype=np.float64),
        n_max=n_max,
        a_max=np.asarray(f2.age_bound, dtype=np.float64),
    )


def with_gilbert_elliott(enc: EncounterSet, *, loss_bad: float = GE_LOSS_BAD) -> EncounterSet:
    """The same encounters with bursty (Gilbert-Elliott) loss of the same mean ``theta`` per broadcaster.

    Per broadcaster: ``loss_good = theta / 4``, ``loss_bad`` (default
    :data:`GE_LOSS_BAD`), ``p_bg`` uniform in [0.02, 0.2] (bad spells of
    5-50 packets on average, drawn from the encounter set's seed) and
    ``p_gb`` such that the stationary loss ``pi_bad loss_bad + (1 - pi_bad)
    loss_good`` equals ``theta``.  ``theta_m`` (what the certificate
    declares) is unchanged: the i.i.d. risk formula is then misapplied, as
    it would be by an operator who measured only the mean loss.
    """
    rng = np.random.default_rng([enc.seed, 7])
    p_bg = rng.uniform(0.02, 0.2, enc.theta.shape)
    lg = enc.theta / 4.0
    pi_bad = (enc.theta - lg) / (loss_bad - lg)
    p_gb = p_bg * pi_bad / (1.0 - pi_bad)
    ge = np.stack([p_gb, p_bg, lg, np.full_like(lg, loss_bad)], axis=-1)
    return replace(enc, ge=ge)


def with_age_aware(enc: EncounterSet) -> EncounterSet:
    """The same encounters with Theorem C's controller: ``R(t) = S + b + b_o + (v_o + v_bo) a(t)`` per pair."""
    if enc.S is None or enc.v_o is None:
        raise DomainError("S", "an age-aware controller needs S and v_o (sample_encounters sets them)")
    R0 = enc.S + enc.b + enc.b[:, ::-1]
    gain = enc.v_o + enc.v_b[:, ::-1]
    return replace(enc, age_aware=np.stack([R0, gain], axis=-1))
