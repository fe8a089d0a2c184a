"""Age of held information on a hold-last-value link, and the probability of loss runs.

Link model (``docs/formula2.md`` section 1, one meaning of every symbol):

- the broadcaster sends one packet every ``T_s`` (s), stamped with the time
  its state was measured (its send time);
- ``tau_dm`` (s) bounds the **transport delay**, receive time minus send
  time, of every packet that counts as received; a packet later than that
  counts as lost (the paper's Remark 3);
- the receiver keeps the newest packet (highest sequence number) it has;
- at most ``n`` packets in a row are lost.

Then the age ``a(t) = t - (send time of the held packet)`` satisfies
``a(t) < tau_dm + (n + 1) T_s`` (:func:`age_bound`).  Proof: let ``k`` be
the last packet with ``k T_s + tau_dm <= t``; every packet up to ``k`` that
was not lost has arrived by ``t``, and one of ``k - n, ..., k`` was not lost,
so the held packet is at least ``k - n``; since packet ``k + 1`` is not yet
due, ``t - k T_s < tau_dm + T_s``.

How likely is a run longer than ``n``?  For independent losses with
probability ``theta`` and ``N`` packets, a run of ``n + 1`` losses starts
either at the first packet or right after a received one, so by the union
bound (:func:`run_probability_bound`)

    P(some run > n) <= theta^(n+1) (1 + (N - n - 1)(1 - theta)).

:func:`run_probability_iid` computes the exact value by dynamic programming
over the length of the current run, and :func:`run_probability_gilbert_elliott`
does the same for a two-state (Gilbert-Elliott) bursty channel, for which the
i.i.d. bound does not hold.  Pure numpy and the standard library; SI units.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from utm.core.domain import FloatArray, check_nonnegative, check_positive, check_unit_interval
from utm.errors import DomainError

__all__ = [
    "FLIGHT_HOUR_S",
    "age_bound",
    "n_max_for_risk",
    "packets_per_hour",
    "run_probability_bound",
    "run_probability_gilbert_elliott",
    "run_probability_iid",
]

FLIGHT_HOUR_S = 3600.0
"""A risk target "per flight hour" counts the packets sent in this many seconds."""

_N_MAX_LIMIT = 100_000
"""Largest loss run a certificate may declare (a run this long is a dead link, not a lossy one)."""


def age_bound(tau_dm: npt.ArrayLike, T_s: npt.ArrayLike, n_max: npt.ArrayLike) -> FloatArray:
    """Upper bound on the age of held information: ``tau_dm + (n_max + 1) T_s`` (s).

    Parameters
    ----------
    tau_dm : bound on the transport delay of a received packet (s), ``>= 0``.
    T_s : send interval (s), ``> 0``.
    n_max : most packets lost in a row, an integer ``>= 0``.

    The bound is strict (the age stays below it) once ``tau_dm + n_max T_s``
    has passed since the first packet.
    """
    tau = check_nonnegative("tau_dm", tau_dm)
    T = check_positive("T_s", T_s)
    n = _check_run("n_max", n_max)
    return tau + (n + 1.0) * T


def _check_run(field: str, value: npt.ArrayLike) -> FloatArray:
    n = check_nonnegative(field, value)
    if np.any(n != np.floor(n)):
        raise DomainError(field, "must be a whole number of packets")
    if np.any(n > _N_MAX_LIMIT):
        raise DomainError(field, f"must be at most {_N_MAX_LIMIT}")
    return n


def packets_per_hour(T_s: float) -> int:
    """Packets sent in one flight hour at interval ``T_s`` (s): ``ceil(3600 / T_s)``."""
    T = float(check_positive("T_s", T_s))
    n = math.ceil(FLIGHT_HOUR_S / T - 1e-9)
    if n > 10**9:
        raise DomainError("T_s", "too small: more than 10^9 packets per hour")
    return n


def run_probability_bound(theta: float, N: int, n: int) -> float:
    """Union bound on ``P(some run of more than n losses among N packets)``, i.i.d. loss ``theta``.

    ``theta^(n+1) (1 + (N - n - 1)(1 - theta))``, capped at 1; 0 when
    ``N <= n`` (no room for such a run).
    """
    th = float(check_unit_interval("theta_m", theta))
    _check_run("n_max", n)
    if n >= N:
        return 0.0
    if th == 0.0:
        return 0.0
    # in logs: theta^(n+1) underflows long before the product is negligible
    log_p = (n + 1) * math.log(th) + math.log1p((N - n - 1) * (1.0 - th))
    return min(1.0, math.exp(log_p))


def run_probability_iid(theta: float, N: int, n: int) -> float:
    """Exact ``P(some run of more than n losses among N packets)``, i.i.d. loss ``theta``.

    Dynamic programme over the length ``j = 0..n`` of the current run; the
    ``N`` steps are taken by repeated squaring of the ``(n+1) x (n+1)``
    transition matrix, so a flight hour at ``T_s = 0.01`` s costs ``log2 N``
    matrix products.
    """
    th = float(check_unit_interval("theta_m", theta))
    _check_run("n_max", n)
    if n >= N or th == 0.0:
        return 0.0
    m = n + 1
    P = np.zeros((m, m))
    P[:, 0] = 1.0 - th  # a received packet ends the run
    P[np.arange(m - 1), np.arange(1, m)] = th  # a loss extends it; from j = n it leaves (absorbed)
    start = np.zeros(m)
    start[0] = 1.0
    alive = start @ _matrix_power(P, N)
    return float(min(1.0, max(0.0, 1.0 - alive.sum())))


def run_probability_gilbert_elliott(
    p_gb: float, p_bg: float, loss_good: float, loss_bad: float, N: int, n: int
) -> float:
    """Exact ``P(some run of more than n losses among N packets)`` on a Gilbert-Elliott channel.

    Per packet the channel moves good -> bad with probability ``p_gb`` and
    bad -> good with ``p_bg``, then the packet is lost with ``loss_good`` or
    ``loss_bad``; it starts in its stationary distribution.  Bursts make long
    runs far likelier than i.i.d. loss at the same mean rate
    ``(p_gb loss_bad + p_bg loss_good) / (p_gb + p_bg)``, which is why the
    i.i.d. bound must not be used for such a link.
    """
    for name, value in (("p_gb", p_gb), ("p_bg", p_bg), ("loss_good", loss_good), ("loss_bad", loss_bad)):
        v = float(check_nonnegative(name, value))
        if v > 1.0:
            raise DomainError(name, f"must be a probability in [0, 1], got {v!r}")
    _check_run("n_max", n)
    if n >= N:
        return 0.0
    if p_gb + p_bg == 0.0:
        raise DomainError("p_bg", "p_gb + p_bg must be > 0 (the channel needs a stationary distribution)")
    m = n + 1
    # state (channel c in {good, bad}, run length j): index c * m + j
    T = np.zeros((2 * m, 2 * m))
    move = np.array([[1.0 - p_gb, p_gb], [p_bg, 1.0 - p_bg]])
    loss = (loss_good, loss_bad)
    for c in range(2):
        for j in range(m):
            for c2 in range(2):
                q = move[c, c2]
                T[c * m + j, c2 * m] += q * (1.0 - loss[c2])
                if j + 1 < m:
                    T[c * m + j, c2 * m + j + 1] += q * loss[c2]
    pi_bad = p_gb / (p_gb + p_bg)
    # the first packet: the channel is stationary before it, then it moves once (stationary stays stationary)
    start = np.zeros(2 * m)
    start[0], start[m] = 1.0 - pi_bad, pi_bad
    alive = start @ _matrix_power(T, N)
    return float(min(1.0, max(0.0, 1.0 - alive.sum())))


def _matrix_power(P: npt.NDArray[np.float64], N: int) -> npt.NDArray[np.float64]:
    result = np.eye(P.shape[0])
    base = P.copy()
    while N:
        if N & 1:
            result = result @ base
        base = base @ base
        N >>= 1
    return result


def n_max_for_risk(theta_m: float, T_s: float, risk_per_hour: float) -> tuple[int, float]:
    """Smallest run bound ``n_max`` whose i.i.d. union bound per flight hour is at most ``risk_per_hour``.

    Returns ``(n_max, bound)`` where ``bound`` is
    :func:`run_probability_bound` at ``theta_m`` over :func:`packets_per_hour`
    packets: the probability, stated by the certificate, that a flight hour
    holds a run longer than ``n_max``.

    Parameters
    ----------
    theta_m : bound on the (independent) loss probability, ``0 <= theta_m < 1``.
    T_s : send interval (s), ``> 0``.
    risk_per_hour : accepted probability per flight hour, ``0 < risk < 1``.
    """
    th = float(check_unit_interval("theta_m", theta_m))
    risk = float(check_positive("risk_per_hour", risk_per_hour))
    if not risk < 1.0:
        raise DomainError("risk_per_hour", f"must be < 1, got {risk!r}")
    N = packets_per_hour(T_s)
    if th == 0.0:
        return 0, 0.0
    # the bound falls by about a factor theta per packet: start near the answer, then step
    # (in logs: the quotient risk / N underflows to 0 for a subnormal risk)
    guess = max(0, int((math.log(risk) - math.log(max(1.0, N * (1.0 - th)))) / math.log(th)) - 2)
    n = min(guess, _N_MAX_LIMIT)
    while n > 0 and run_probability_bound(th, N, n - 1) <= risk:
        n -= 1
    while run_probability_bound(th, N, n) > risk:
        n += 1
        if n > _N_MAX_LIMIT:
            raise DomainError("theta_m", f"no loss run up to {_N_MAX_LIMIT} packets meets risk {risk:g} per hour")
    return n, run_probability_bound(th, N, n)
