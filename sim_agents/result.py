"""What a simulation run recorded: truth, estimates, commands, the packet stream and per-pair distances.

Arrays are indexed ``[step, vehicle]`` or ``[step, pair]``; ``t`` is in
seconds from the scenario start, positions in metres (airspace ENU),
velocities in m/s.  Directed pair ``m`` is ownship ``own[m]`` against
obstacle ``obs[m]`` (indices into ``ids``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_agents.dynamics import FloatArray
from sim_agents.link import Packets
from utm.errors import DomainError

__all__ = ["PairLog", "SimResult"]


@dataclass(frozen=True)
class PairLog:
    """Per directed pair ``own[m] <- obs[m]`` and step.

    ``true_distance`` is ``||p_i - p_j||``; ``xi_tilde`` the true filtered
    distance ``||xi_i - xi_j||`` (both built with ``l_i``); ``e_o`` the
    onboard estimated filtered distance ``||xi_hat_i - xi_hat_o||`` from the
    ownship's own estimate and the obstacle's held broadcast (NaN before the
    first packet); ``r_s_plus_r_o`` and ``r_m_plus_r_o`` the two thresholds.
    ``avoided`` says whether the ownship's controller reacts to the obstacle.
    """

    own: npt.NDArray[np.intp]
    obs: npt.NDArray[np.intp]
    avoided: npt.NDArray[np.bool_]
    true_distance: FloatArray
    xi_tilde: FloatArray
    e_o: FloatArray
    r_s_plus_r_o: FloatArray
    r_m_plus_r_o: FloatArray


@dataclass(frozen=True)
class SimResult:
    """A recorded run of one scenario (see the module docstring for shapes and units)."""

    scenario: str
    case: str | None
    ids: tuple[str, ...]
    kinds: tuple[str, ...]
    t: FloatArray
    p: FloatArray
    v: FloatArray
    xi_hat: FloatArray
    eps: FloatArray
    v_c: FloatArray
    packets: Packets
    pairs: PairLog

    def pair(self, ownship: str, obstacle: str) -> int:
        """Index of the directed pair ``ownship <- obstacle`` in :attr:`pairs`."""
        i, j = self.ids.index(ownship), self.ids.index(obstacle)
        hit = np.flatnonzero((self.pairs.own == i) & (self.pairs.obs == j))
        if hit.size == 0:
            raise DomainError("pair", f"{ownship} <- {obstacle} was not recorded")
        return int(hit[0])

    def pairs_of(self, ownship: str, *, avoided_only: bool = True) -> npt.NDArray[np.intp]:
        """Pair indices with ``ownship`` as ownship (those its controller avoids, by default)."""
        i = self.ids.index(ownship)
        mask = self.pairs.own == i
        if avoided_only:
            mask &= self.pairs.avoided
        return np.flatnonzero(mask)

    def margin_e_o(self, pairs: npt.ArrayLike) -> FloatArray:
        """``min over pairs of ||e_o|| - (r_s + r_o)`` per step (m); < 0 breaks Theorem 1's claim."""
        idx = np.asarray(pairs, dtype=np.intp)
        return np.asarray(np.nanmin(self.pairs.e_o[:, idx] - self.pairs.r_s_plus_r_o[idx], axis=1))

    def margin_true(self, pairs: npt.ArrayLike) -> FloatArray:
        """``min over pairs of ||p_i - p_j|| - (r_m + r_o)`` per step (m); < 0 is a collision."""
        idx = np.asarray(pairs, dtype=np.intp)
        return np.asarray(np.min(self.pairs.true_distance[:, idx] - self.pairs.r_m_plus_r_o[idx], axis=1))

    def first_time_below(self, margin: FloatArray) -> float | None:
        """First recorded time (s) at which ``margin < 0``, or ``None`` if never."""
        hit = np.flatnonzero(margin < 0)
        return None if hit.size == 0 else float(self.t[hit[0]])
