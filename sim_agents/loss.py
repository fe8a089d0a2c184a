"""Packet-loss models of the broadcast link: i.i.d. (Bernoulli) and bursty (Gilbert-Elliott).

A model holds one state per broadcaster and draws, per packet, whether it is
lost.  :class:`sim_agents.link.BroadcastLink` calls :meth:`LossModel.draw`
once per send call with the indices of the broadcasters sending then, in
ascending order, and the link's loss stream.

- :class:`BernoulliLoss` is Assumption 2's loss: each packet lost with
  ``theta_j``, independently (one ``rng.random(k)`` per call, so seeds give
  the realisations they always gave).
- :class:`GilbertElliottLoss` is the two-state burst channel of
  :func:`utm.core.run_probability_gilbert_elliott`, with exactly its
  definition: per packet the channel first moves good -> bad with ``p_gb``
  or bad -> good with ``p_bg``, then the packet is lost with ``loss_good``
  or ``loss_bad``; the channel is stationary before the first packet.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray
from utm.errors import DomainError

__all__ = ["BernoulliLoss", "GilbertElliottLoss", "LossModel"]

BoolArray = npt.NDArray[np.bool_]


def _probabilities(name: str, value: npt.ArrayLike, n: int | None) -> FloatArray:
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1 or (n is not None and arr.shape != (n,)):
        raise DomainError(name, f"needs one value per broadcaster ({n}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any((arr < 0) | (arr > 1)):
        raise DomainError(name, "must be in [0, 1]")
    return arr


class LossModel(Protocol):
    """What the link needs of a loss model (``n`` broadcasters)."""

    n: int

    def draw(self, idx: npt.NDArray[np.intp], rng: np.random.Generator) -> BoolArray:
        """Lost mask for one packet of each broadcaster in ``idx`` (ascending, no repeats)."""
        ...

    @property
    def mean_loss(self) -> FloatArray:
        """(n,) long-run fraction of packets lost."""
        ...

    @property
    def worst_loss(self) -> FloatArray:
        """(n,) largest probability that a packet is lost whatever came before it.

        An i.i.d. loss at this rate bounds every run probability of the model
        (``P(m given packets all lost) <= worst_loss ** m``), so it is a valid
        ``theta_m`` for the i.i.d. bound.
        """
        ...


class BernoulliLoss:
    """Each packet of broadcaster ``j`` lost with probability ``theta[j]``, independently."""

    def __init__(self, theta: npt.ArrayLike) -> None:
        self.theta = _probabilities("theta", theta, None)
        self.n = int(self.theta.shape[0])

    def draw(self, idx: npt.NDArray[np.intp], rng: np.random.Generator) -> BoolArray:
        """Lost mask for one packet of each broadcaster in ``idx``: one ``rng.random(len(idx))``."""
        return rng.random(idx.shape[0]) < self.theta[idx]

    @property
    def mean_loss(self) -> FloatArray:
        """(n,) ``theta``."""
        return self.theta

    @property
    def worst_loss(self) -> FloatArray:
        """(n,) ``theta``."""
        return self.theta


class GilbertElliottLoss:
    """Two-state burst loss per broadcaster (see the module docstring for the exact definition).

    Parameters
    ----------
    p_gb, p_bg : (n,) per-packet probabilities of moving good -> bad and
        bad -> good; ``p_gb + p_bg > 0`` so a stationary distribution exists.
    loss_good, loss_bad : (n,) loss probability of a packet sent in each state.
    """

    def __init__(
        self,
        p_gb: npt.ArrayLike,
        p_bg: npt.ArrayLike,
        loss_good: npt.ArrayLike,
        loss_bad: npt.ArrayLike,
    ) -> None:
        self.p_gb = _probabilities("p_gb", p_gb, None)
        n = int(self.p_gb.shape[0])
        self.p_bg = _probabilities("p_bg", p_bg, n)
        self.loss_good = _probabilities("loss_good", loss_good, n)
        self.loss_bad = _probabilities("loss_bad", loss_bad, n)
        if np.any(self.p_gb + self.p_bg == 0):
            raise DomainError("p_bg", "p_gb + p_bg must be > 0 (the channel needs a stationary distribution)")
        self.n = n
        self.pi_bad = self.p_gb / (self.p_gb + self.p_bg)
        self.bad = np.zeros(n, dtype=bool)
        """Channel state of each broadcaster after its latest packet."""
        self.started = np.zeros(n, dtype=bool)

    def draw(self, idx: npt.NDArray[np.intp], rng: np.random.Generator) -> BoolArray:
        """Move each channel in ``idx`` once, then draw the loss: one ``rng.random((2, len(idx)))``.

        A channel's first packet takes its state straight from the stationary
        distribution: stationary, then one move, is stationary again.
        """
        u = rng.random((2, idx.shape[0]))
        bad_before = self.bad[idx]
        p_bad_now = np.where(bad_before, 1.0 - self.p_bg[idx], self.p_gb[idx])
        p_bad_now = np.where(self.started[idx], p_bad_now, self.pi_bad[idx])
        bad = u[0] < p_bad_now
        self.bad[idx] = bad
        self.started[idx] = True
        lost: BoolArray = u[1] < np.where(bad, self.loss_bad[idx], self.loss_good[idx])
        return lost

    @property
    def mean_loss(self) -> FloatArray:
        """(n,) ``(p_gb loss_bad + p_bg loss_good) / (p_gb + p_bg)``."""
        return self.pi_bad * self.loss_bad + (1.0 - self.pi_bad) * self.loss_good

    @property
    def worst_loss(self) -> FloatArray:
        """(n,) ``max(loss_good, loss_bad)``: the loss of a packet given any past is a mix of the two."""
        return np.maximum(self.loss_good, self.loss_bad)
