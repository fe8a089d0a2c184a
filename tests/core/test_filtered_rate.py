"""The filtered-rate bound for an obstacle UAV with its own maneuver constant, checked by simulation.

v_o = v_m,o * max(1, 2 l_o / l_own - 1) bounds ||xi_o'|| when the ownship builds
xi_o = p_o + v_o / l_own.  Here the obstacle flies the exact model with random
and worst-case commands; we measure ||xi_o'|| by finite differences of xi_o
along the trajectory and compare.
"""

import numpy as np
import pytest

from utm.core import filtered_rate_bound


def fly(l_o: float, v_m_o: float, commands: np.ndarray, v0: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold integration of p' = v, v' = -l_o (v - v_c); returns p, v at every step."""
    decay = np.exp(-l_o * h)
    p = np.zeros(3)
    v = v0.copy()
    ps, vs = [p.copy()], [v.copy()]
    for c in commands:
        c = c * min(1.0, v_m_o / max(np.linalg.norm(c), 1e-300))
        p = p + c * h + (v - c) * (1 - decay) / l_o
        v = c + (v - c) * decay
        ps.append(p.copy())
        vs.append(v.copy())
    return np.array(ps), np.array(vs)


def max_filtered_rate(l_own: float, ps: np.ndarray, vs: np.ndarray, h: float) -> float:
    xi = ps + vs / l_own
    return float(np.max(np.linalg.norm(np.diff(xi, axis=0), axis=1) / h))


@pytest.mark.parametrize("k", [0.25, 0.5, 1.0, 1.5, 2.0, 4.0])
def test_bound_holds_and_is_reached_by_the_worst_case(k: float) -> None:
    l_own, v_m_o, h = 2.0, 3.0, 1e-4
    l_o = k * l_own
    bound = float(filtered_rate_bound(v_m_o, l_o, l_own))
    u = np.array([1.0, 0.0, 0.0])
    if k > 1:
        # full reversal: moving at -v_m,o u, command +v_m,o u
        v0, cmd = -v_m_o * u, v_m_o * u
    else:
        v0, cmd = v_m_o * u, v_m_o * u
    ps, vs = fly(l_o, v_m_o, np.tile(cmd, (50, 1)), v0, h)
    worst = max_filtered_rate(l_own, ps, vs, h)
    assert worst <= bound * (1 + 1e-9)
    assert worst >= 0.99 * bound  # the bound is tight


def test_bound_holds_for_random_bang_bang_commands() -> None:
    rng = np.random.default_rng(7)
    h = 1e-3
    for _ in range(40):
        l_own = rng.uniform(0.5, 6.0)
        l_o = rng.uniform(0.5, 6.0)
        v_m_o = rng.uniform(0.5, 15.0)
        # commands switching direction every few steps, always at full speed
        dirs = rng.normal(size=(60, 3))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        commands = np.repeat(dirs * v_m_o, 20, axis=0)
        v0 = rng.normal(size=3)
        v0 *= rng.uniform(0, v_m_o) / np.linalg.norm(v0)
        ps, vs = fly(l_o, v_m_o, commands, v0, h)
        assert max_filtered_rate(l_own, ps, vs, h) <= float(filtered_rate_bound(v_m_o, l_o, l_own)) * (1 + 1e-6)


def test_same_l_gives_the_papers_v_o() -> None:
    assert float(filtered_rate_bound(5.0, 3.0, 3.0)) == 5.0
