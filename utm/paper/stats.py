"""Exact binomial confidence intervals for event counts (collisions, violations).

The Monte Carlo study reports counts of rare events (often zero) out of ``n``
independent encounters; a normal-approximation interval is useless there,
so the exact Clopper-Pearson interval is used: the set of ``p`` for which
the observed count is not in either ``alpha / 2`` tail.
"""

from __future__ import annotations

from dataclasses import dataclass

from scipy.stats import beta

from utm.errors import DomainError

__all__ = ["Proportion", "clopper_pearson"]


@dataclass(frozen=True)
class Proportion:
    """``k`` events in ``n`` trials with a two-sided ``confidence`` interval ``[low, high]`` for the rate."""

    k: int
    n: int
    low: float
    high: float
    confidence: float

    @property
    def rate(self) -> float:
        """Observed rate ``k / n`` (0 for ``n = 0``)."""
        return self.k / self.n if self.n else 0.0

    def as_dict(self) -> dict[str, float | int]:
        return {"k": self.k, "n": self.n, "rate": self.rate, "low": self.low, "high": self.high}


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> Proportion:
    """Exact (Clopper-Pearson) interval for a binomial rate.

    ``low = Beta(alpha/2; k, n - k + 1)`` (0 if ``k = 0``) and
    ``high = Beta(1 - alpha/2; k + 1, n - k)`` (1 if ``k = n``), with
    ``alpha = 1 - confidence``.  For ``k = 0`` the upper end is
    ``1 - (alpha/2)^(1/n)`` (about ``3.69 / n`` at 95 %, the "rule of three" two-sided).
    """
    if not (isinstance(k, int) and isinstance(n, int)) or n < 1 or not 0 <= k <= n:
        raise DomainError("k", f"need integers 0 <= k <= n, n >= 1; got k={k!r}, n={n!r}")
    if not 0 < confidence < 1:
        raise DomainError("confidence", f"must be in (0, 1), got {confidence!r}")
    alpha = 1.0 - confidence
    low = 0.0 if k == 0 else float(beta.ppf(alpha / 2, k, n - k + 1))
    high = 1.0 if k == n else float(beta.ppf(1 - alpha / 2, k + 1, n - k))
    return Proportion(k=k, n=n, low=low, high=high, confidence=confidence)
