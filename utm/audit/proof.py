"""After the flight: do the recorded broadcasts prove a pair apart throughout? (Theorem A on the recording.)

The live monitor judges with what has arrived, so its ages include the
transport delay (Theorem A', ``docs/formula2.md``).  Afterwards every
received packet is at hand, and each instant can be judged with the packets
sent closest to it:

- at the send time ``s_i`` of each ownship broadcast, take the obstacle
  broadcast sent closest to it, at ``s_j`` (before or after);
- then ``||xi(s_i) - xi_o(s_i)|| >= ||xi_hat_i - xi_hat_j|| - b - b_o - v_o |s_i - s_j|``
  (the obstacle's filtered position moves at most ``v_o`` per second);
- between two ownship broadcasts, any instant is within half the gap of
  one of them, and the filtered distance changes at most ``v_m + v_o`` per
  second.

So ``margin = min_i (||xi_hat_i - xi_hat_j|| - b - b_o - v_o |s_i - s_j| - (v_m + v_o) g_i / 2 - S)``
with ``g_i`` the larger gap next to sample ``i``, ``S = sqrt((r_m + r_o)^2 + r_v^2)``.
``margin >= 0`` proves the filtered distance ``>= S`` from the first to the
last ownship broadcast of the period, hence (Proposition 2) no contact then,
under the certificate's bounds and synchronised clocks.  A live violation
with ``margin >= 0`` was the data's age, not the geometry.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from utm.audit.evidence import Track
from utm.core import r_v, separation_core

__all__ = ["proof_margin"]

FloatArray = npt.NDArray[np.float64]


def proof_margin(
    own: Track, obs: Track, *, l_own: float, r_m: float, r_o: float, v_m: float, v_o: float, b: float, b_o: float
) -> tuple[float, int] | None:
    """``(margin m, send time ns of the worst ownship sample)``; ``None`` below two ownship samples or none of the
    obstacle.  ``l_own`` (1/s), radii (m), speed bounds (m/s) and noise bounds (m) are the certificate's."""
    if len(own) < 2 or len(obs) < 1 or l_own <= 0:
        return None
    S = float(separation_core(r_m, r_o, r_v(v_m, v_o, l_own)))
    o1 = np.argsort(own.send_ns, kind="stable")
    o2 = np.argsort(obs.send_ns, kind="stable")
    s_i, s_o = own.send_ns[o1], obs.send_ns[o2]
    # the obstacle broadcast sent closest to each ownship broadcast
    right = np.clip(np.searchsorted(s_o, s_i), 0, s_o.size - 1)
    left = np.clip(right - 1, 0, s_o.size - 1)
    take_left = np.abs(s_i - s_o[left]) <= np.abs(s_o[right] - s_i)
    j = np.where(take_left, left, right)
    dt_o = np.abs(s_i - s_o[j]) / 1e9
    xi_own = own.pos[o1] + own.vel[o1] / l_own
    xi_obs = obs.pos[o2[j]] + obs.vel[o2[j]] / l_own
    e = np.linalg.norm(xi_own - xi_obs, axis=1)
    gaps = np.diff(s_i) / 1e9
    g = np.maximum(np.r_[0.0, gaps], np.r_[gaps, 0.0])
    m = e - b - b_o - v_o * dt_o - (v_m + v_o) * g / 2.0 - S
    k = int(np.argmin(m))
    return float(m[k]), int(s_i[k])
