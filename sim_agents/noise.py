"""Navigation-noise generators within the bounds of Assumption 1: ``||eps|| <= b``, ``||eps'|| <= v_b``.

Each generator drives ``n`` vehicles at once from per-vehicle bounds ``b``
(m) and ``v_b`` (m/s), is seeded by a :class:`numpy.random.Generator`, and
is advanced by the engine's fixed step ``h``.  "Rate" means the sampled
path's ``||eps(t + h) - eps(t)|| / h``, the slope of the piecewise-linear
path through the samples; every generator keeps it ``<= v_b`` exactly.

- :class:`ZeroNoise`: ``eps = 0`` (Table I case A).
- :class:`RandomWalkNoise`: a persistent random walk at speed ``v_b`` whose
  heading diffuses, reflected at the sphere ``||eps|| = b``.
- :class:`RotatingNoise`: ``eps = b (cos(w t) e1 + sin(w t) e2)`` with
  ``w = v_b / b``; it sits on both bounds at every instant.
- :class:`AdversarialNoise`: moves at ``v_b`` along (or against) the
  direction the engine supplies each step — the one that shrinks the
  estimated distance of the vehicle's most critical pair fastest — and is
  projected back onto the ball; "swing" charges to the far bound while the
  pair is clear and attacks at full rate once it is close (the worst case
  for Theorem 1 (iii)), "away" hides up to ``b`` of true closeness (the
  worst case for Theorem 2's ``b + b_o``).

Reflection and projection onto the ball are both non-expansive for points
inside it, which is why the rate bound survives them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray
from utm.errors import DomainError

__all__ = [
    "NOISE_MODELS",
    "AdversarialNoise",
    "NoiseGenerator",
    "RandomWalkNoise",
    "RotatingNoise",
    "ZeroNoise",
    "make_noise",
]


def _bounds(name: str, value: npt.ArrayLike) -> FloatArray:
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise DomainError(name, f"must be a finite bound >= 0 per vehicle, got {value!r}")
    return arr


def _random_unit(rng: np.random.Generator, n: int) -> FloatArray:
    x = rng.standard_normal((n, 3))
    norm = np.linalg.norm(x, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    return np.asarray(x / norm, dtype=np.float64)


class NoiseGenerator(ABC):
    """``n`` noise processes with bounds ``b`` (m) and ``v_b`` (m/s), shape (n,) each."""

    name: ClassVar[str]
    needs_direction: ClassVar[bool] = False

    def __init__(self, b: npt.ArrayLike, v_b: npt.ArrayLike, rng: np.random.Generator) -> None:
        self.b = _bounds("b", b)
        self.v_b = _bounds("v_b", v_b)
        if self.b.shape != self.v_b.shape:
            raise DomainError("v_b", f"needs one value per vehicle ({self.b.shape[0]}), got {self.v_b.shape[0]}")
        self.n = self.b.shape[0]
        self.rng = rng

    @abstractmethod
    def start(self) -> FloatArray:
        """The noise at the first step, (n, 3) m."""

    @abstractmethod
    def advance(self, h: float, toward: FloatArray | None = None, margin: FloatArray | None = None) -> FloatArray:
        """The noise ``h`` seconds after the previous sample, (n, 3) m.

        ``toward`` (n, 3) unit vectors and ``margin`` (n,) metres are used only
        by generators with ``needs_direction`` (:class:`AdversarialNoise`).
        """


class ZeroNoise(NoiseGenerator):
    """No navigation error (Table I case A)."""

    name = "zero"

    def start(self) -> FloatArray:
        return np.zeros((self.n, 3))

    def advance(self, h: float, toward: FloatArray | None = None, margin: FloatArray | None = None) -> FloatArray:
        return np.zeros((self.n, 3))


class RandomWalkNoise(NoiseGenerator):
    """Persistent random walk at speed ``v_b``, reflected at ``||eps|| = b``.

    The heading ``d`` diffuses on the unit sphere with correlation time
    ``tau_c`` (s, default ``b / v_b``: about one crossing of the ball), so the
    walk reaches the boundary within a few ``tau_c`` instead of the very long
    time a memoryless walk of steps ``v_b h`` would take.  At the boundary
    the overshoot is reflected radially and the heading specularly.
    """

    name = "random_walk"

    def __init__(
        self, b: npt.ArrayLike, v_b: npt.ArrayLike, rng: np.random.Generator, tau_c: float | None = None
    ) -> None:
        super().__init__(b, v_b, rng)
        if tau_c is not None and not (np.isfinite(tau_c) and tau_c > 0):
            raise DomainError("tau_c", f"must be > 0, got {tau_c!r}")
        default = np.divide(self.b, self.v_b, out=np.ones_like(self.b), where=self.v_b > 0)
        self.tau_c = np.full(self.n, tau_c) if tau_c is not None else np.maximum(default, 1e-9)
        self._eps = np.zeros((self.n, 3))
        self._d = np.zeros((self.n, 3))

    def start(self) -> FloatArray:
        # Uniform in the ball: direction uniform, radius b * U^(1/3).
        radius = self.b * self.rng.random(self.n) ** (1.0 / 3.0)
        self._eps = np.asarray(_random_unit(self.rng, self.n) * radius[:, None], dtype=np.float64)
        self._d = _random_unit(self.rng, self.n)
        return self._eps.copy()

    def advance(self, h: float, toward: FloatArray | None = None, margin: FloatArray | None = None) -> FloatArray:
        kick = self.rng.standard_normal((self.n, 3)) * np.sqrt(2.0 * h / self.tau_c)[:, None]
        d = self._d + kick
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
        y = self._eps + (self.v_b * h)[:, None] * d
        r = np.linalg.norm(y, axis=1)
        out = r > self.b
        if out.any():
            normal = y[out] / r[out, None]
            r_new = np.maximum(2.0 * self.b[out] - r[out], 0.0)  # mirror in the sphere
            y[out] = normal * r_new[:, None]
            d_out = d[out]
            d[out] = d_out - 2.0 * np.sum(d_out * normal, axis=1, keepdims=True) * normal
        self._eps, self._d = y, d
        return y.copy()


class RotatingNoise(NoiseGenerator):
    """``eps(t) = b (cos(w t + phi) e1 + sin(w t + phi) e2)``, ``w = v_b / b`` (rad/s).

    ``||eps|| = b`` and ``||eps'|| = v_b`` at every instant: both bounds of
    Assumption 1 are reached all the time (the sampled chord rate is
    ``v_b * sinc``, short of ``v_b`` by ``(w h)^2 / 24``).  The plane
    ``(e1, e2)`` and phase ``phi`` are random per vehicle, or horizontal
    (east/north) with ``horizontal=True``.
    """

    name = "rotating"

    def __init__(
        self, b: npt.ArrayLike, v_b: npt.ArrayLike, rng: np.random.Generator, horizontal: bool = False
    ) -> None:
        super().__init__(b, v_b, rng)
        self.horizontal = horizontal
        self._k = 0
        self._h = 0.0
        self.omega = np.divide(self.v_b, self.b, out=np.zeros_like(self.b), where=self.b > 0)
        self._e1 = np.zeros((self.n, 3))
        self._e2 = np.zeros((self.n, 3))
        self._phi = np.zeros(self.n)

    def start(self) -> FloatArray:
        if self.horizontal:
            self._e1 = np.tile([1.0, 0.0, 0.0], (self.n, 1))
            self._e2 = np.tile([0.0, 1.0, 0.0], (self.n, 1))
        else:
            self._e1 = _random_unit(self.rng, self.n)
            # Gram-Schmidt of a second random vector (degenerate with probability 0; then use z or x).
            other = _random_unit(self.rng, self.n)
            e2 = other - np.sum(other * self._e1, axis=1, keepdims=True) * self._e1
            length = np.linalg.norm(e2, axis=1)
            bad = length < 1e-9
            if bad.any():
                axis = np.where(np.abs(self._e1[bad, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
                e2[bad] = np.cross(self._e1[bad], axis)
                length[bad] = np.linalg.norm(e2[bad], axis=1)
            self._e2 = e2 / length[:, None]
        self._phi = np.asarray(self.rng.uniform(0.0, 2.0 * np.pi, self.n), dtype=np.float64)
        self._k = 0
        return self._at(0.0)

    def _at(self, t: float) -> FloatArray:
        angle = self.omega * t + self._phi
        return np.asarray(
            self.b[:, None] * (np.cos(angle)[:, None] * self._e1 + np.sin(angle)[:, None] * self._e2),
            dtype=np.float64,
        )

    def advance(self, h: float, toward: FloatArray | None = None, margin: FloatArray | None = None) -> FloatArray:
        # Time as step count times h, so the phase does not drift by summed rounding.
        if self._k and h != self._h:
            raise DomainError("h", "a rotating noise is advanced with one fixed step")
        self._h = h
        self._k += 1
        return self._at(self._k * h)


class AdversarialNoise(NoiseGenerator):
    """Moves at ``v_b`` along ``+/- toward`` and is projected onto ``||eps|| <= b``.

    The engine passes, per vehicle, the unit direction that shrinks the
    estimated distance of its most critical pair fastest (``-e_o/||e_o||``
    for an ownship's own noise, ``+e_o/||e_o||`` for a broadcaster's) and
    that pair's margin ``||e_o|| - (r_s + r_o)`` (m).  Modes:

    - ``"toward"``: always along ``toward`` (reaches ``||eps|| = b`` and then
      holds there: a static worst-case offset);
    - ``"away"``: always against it, so the estimate overstates the
      separation by up to ``b`` (the worst case for Theorem 2's ``b + b_o``);
    - ``"swing"``: against it while the margin is above ``trigger`` (m,
      "charging" to the far bound while the controller is idle), along it
      once the margin drops below: the noise then spends its whole range
      ``2 b`` at the full rate ``v_b`` exactly when the controller is on the
      sphere, the worst case for Theorem 1 (iii)'s ``v_m >= v_o + v_b + v_bo``.

    Starts at ``eps = 0``.  Rows with a zero ``toward`` do not move.
    """

    name = "adversarial"
    needs_direction = True
    MODES: ClassVar[tuple[str, ...]] = ("toward", "away", "swing")

    def __init__(
        self,
        b: npt.ArrayLike,
        v_b: npt.ArrayLike,
        rng: np.random.Generator,
        mode: str = "swing",
        trigger: float = 10.0,
    ) -> None:
        super().__init__(b, v_b, rng)
        if mode not in self.MODES:
            raise DomainError("mode", f"must be one of {self.MODES}, got {mode!r}")
        if not (np.isfinite(trigger) and trigger >= 0):
            raise DomainError("trigger", f"must be a distance >= 0 (m), got {trigger!r}")
        self.mode = mode
        self.trigger = float(trigger)
        self._eps = np.zeros((self.n, 3))

    def start(self) -> FloatArray:
        self._eps = np.zeros((self.n, 3))
        return self._eps.copy()

    def advance(self, h: float, toward: FloatArray | None = None, margin: FloatArray | None = None) -> FloatArray:
        if toward is None:
            raise DomainError("toward", "the adversarial noise needs a direction per vehicle")
        if self.mode == "toward":
            sign = np.ones(self.n)
        elif self.mode == "away":
            sign = -np.ones(self.n)
        else:
            m = np.full(self.n, -np.inf) if margin is None else np.asarray(margin, dtype=np.float64)
            sign = np.where(m < self.trigger, 1.0, -1.0)
        y = self._eps + (sign * self.v_b * h)[:, None] * toward
        r = np.linalg.norm(y, axis=1)
        over = r > self.b
        scale = np.ones_like(r)
        np.divide(self.b, r, out=scale, where=over)
        self._eps = np.asarray(y * scale[:, None], dtype=np.float64)
        return self._eps.copy()


NOISE_MODELS: dict[str, type[NoiseGenerator]] = {
    cls.name: cls for cls in (ZeroNoise, RandomWalkNoise, RotatingNoise, AdversarialNoise)
}
"""Generators by the name a scenario file uses."""


def make_noise(
    model: str, b: npt.ArrayLike, v_b: npt.ArrayLike, rng: np.random.Generator, **options: object
) -> NoiseGenerator:
    """Build the generator named ``model`` (a key of :data:`NOISE_MODELS`) with its options."""
    try:
        cls = NOISE_MODELS[model]
    except KeyError:
        raise DomainError("noise", f"unknown noise model {model!r}; known: {sorted(NOISE_MODELS)}") from None
    try:
        return cls(b, v_b, rng, **options)
    except TypeError as exc:
        raise DomainError("noise", f"bad options for {model!r}: {exc}") from None
