"""Random two-body encounters for the Monte Carlo study, with radii certified by :mod:`utm.core`.

Three study arms (``ARMS``):

- ``"certified"``: a non-cooperative obstacle (straight or pursuing) whose
  ``v_o`` keeps Theorem 1 condition (iii) ``v_m >= v_o + v_b + v_bo``
  (a fifth of the draws sit exactly on its boundary);
- ``"violated"``: the same, with ``v_o`` 1.1-2x over what (iii) allows;
- ``"cooperative"``: the obstacle is a UAV with the same controller
  (Remark 6), ``v_m,o`` 0.5-1.5x the ownship's, so (iii) often fails.

Every draw is within the declared bounds: ``||eps|| <= b``,
``||eps'|| <= v_b`` (the generators guarantee it), per-packet loss
``theta <= theta_m``, and the age of a held value without loss
(link delay plus the wait for the next packet, ``tau_d`` "including the
broadcast period" in Assumption 2) ``<= tau_dm``.  ``l`` differs per
vehicle; an obstacle UAV's ``v_o`` is :func:`utm.core.filtered_rate_bound`.
Distances in m, times in s, speeds in m/s.
"""

from __future__ import annotations

import numpy as np

from sim_agents.dynamics import FloatArray
from utm.core import RadiusInputs, certify, filtered_rate_bound
from utm.errors import DomainError
from utm.paper.batch import COOPERATIVE, NOISE_CHOICES, PURSUIT, STRAIGHT, EncounterSet

__all__ = ["ARMS", "T_S_CHOICES", "sample_encounters"]

ARMS = ("certified", "violated", "cooperative")
T_S_CHOICES = (0.02, 0.04, 0.1, 0.2, 0.5)
"""Broadcast intervals (s), whole multiples of the default step 0.02 s."""


def _unit(rng: np.random.Generator, M: int, max_elev_deg: float) -> FloatArray:
    az = rng.uniform(0, 2 * np.pi, M)
    el = np.radians(rng.uniform(-max_elev_deg, max_elev_deg, M))
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)


def _perpendicular(rng: np.random.Generator, u: FloatArray) -> FloatArray:
    w = rng.standard_normal(u.shape)
    w -= np.sum(w * u, axis=1, keepdims=True) * u
    return np.asarray(w / np.linalg.norm(w, axis=1, keepdims=True), dtype=np.float64)


def sample_encounters(arm: str, M: int, seed: int, *, h: float = 0.02, duration: float = 60.0) -> EncounterSet:
    """``M`` random encounters of study ``arm`` (see the module docstring), reproducible from ``seed``."""
    if arm not in ARMS:
        raise DomainError("arm", f"must be one of {ARMS}, got {arm!r}")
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
    # Link of each broadcaster: T_s, declared tau_dm >= T_s and theta_m; injected delay and loss within them.
    T_s = rng.choice(T_S_CHOICES, (M, 2))
    period = np.rint(T_s / h).astype(np.int64)
    tau_dm_steps = np.maximum(period, np.floor(U(0.0, 2.0, (M, 2)) / h + 1e-9).astype(np.int64))
    tau_dm = tau_dm_steps * h
    worst_delay = tau_dm_steps - period + 1  # age of a held value <= delay + period - 1 steps <= tau_dm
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
    own = RadiusInputs(
        r_m=radius[:, 0],
        l=l[:, 0],
        v_m=v_m[:, 0],
        b=b[:, 0],
        v_b=v_b[:, 0],
        r_o=radius[:, 1],
        v_o=v_o,
        b_o=b[:, 1],
        v_bo=v_b[:, 1],
        T_s=T_s[:, 1],
        tau_dm=tau_dm[:, 1],
        theta_m=theta_m[:, 1],
    )
    cert = certify(own)
    rev = certify(
        RadiusInputs(
            r_m=radius[:, 1],
            l=l[:, 1],
            v_m=v_m[:, 1],
            b=b[:, 1],
            v_b=v_b[:, 1],
            r_o=radius[:, 0],
            v_o=filtered_rate_bound(v_m[:, 0], l[:, 0], l[:, 1]),
            b_o=b[:, 0],
            v_bo=v_b[:, 0],
            T_s=T_s[:, 0],
            tau_dm=tau_dm[:, 0],
            theta_m=theta_m[:, 0],
        )
    )
    R = np.stack([cert.r_s_plus_r_o, rev.r_s_plus_r_o], axis=1)
    # Geometry: ownship at the origin, the obstacle outside both spheres with room for r_v and the noise.
    p0 = np.zeros((M, 2, 3))
    v0 = np.zeros((M, 2, 3))
    goal = np.zeros((M, 2, 3))
    v0[:, 0] = _unit(rng, M, 90.0) * (U(0.0, 1.0, M) * v_m[:, 0])[:, None]
    flies = rng.random(M) < 0.5
    goal[:, 0] = np.where(flies[:, None], _unit(rng, M, 10.0) * 100.0, 0.0)
    u = _unit(rng, M, 20.0)
    D = R.max(axis=1) + cert.r_v + b.sum(axis=1) + U(2.0, 30.0, M)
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
        noise=rng.integers(0, len(NOISE_CHOICES), M),
        R=R,
        r_s=np.asarray(cert.r_s, dtype=np.float64),
        h=h,
        duration=duration,
        seed=int(np.random.SeedSequence([seed, ARMS.index(arm), 1]).generate_state(1)[0]),
    )
