"""Which certificate of a directed pair was in force when: the pair's time line cut into periods.

A certificate is in force from its issue (or from the registry load that
first showed it) until it is superseded, revoked, expires or leaves the
registry, and at the latest until the next certificate of the same pair
comes into force.  Times not covered by any certificate form
*uncertified* periods (``certificate is None``).  Times are ns since the
Unix epoch; ``None`` bounds are open (before / after the recording).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.audit.evidence import Certificate

__all__ = ["Period", "overlaps", "pair_periods"]

_MIN = np.iinfo(np.int64).min
_MAX = np.iinfo(np.int64).max


@dataclass(frozen=True)
class Period:
    """``[start_ns, end_ns)`` under one certificate (``None``: no certificate in force)."""

    certificate: Certificate | None
    start_ns: int | None
    end_ns: int | None

    def mask(self, t_ns: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
        """Which of ``t_ns`` fall inside the period."""
        lo = _MIN if self.start_ns is None else self.start_ns
        hi = _MAX if self.end_ns is None else self.end_ns
        return (t_ns >= lo) & (t_ns < hi)

    def contains(self, t_ns: int) -> bool:
        return (self.start_ns is None or t_ns >= self.start_ns) and (self.end_ns is None or t_ns < self.end_ns)

    @property
    def ended_by(self) -> str:
        if self.certificate is None:
            return ""
        if self.end_ns is not None and self.end_ns != self.certificate.in_force_until_ns:
            return "superseded by the next certificate of the pair"
        return self.certificate.ended_by


def overlaps(p: Period, lo_ns: int, hi_ns: int) -> bool:
    """Whether ``p`` shares any time with ``[lo_ns, hi_ns]``."""
    return (p.start_ns is None or p.start_ns <= hi_ns) and (p.end_ns is None or p.end_ns > lo_ns)


def pair_periods(certs: Sequence[Certificate]) -> list[Period]:
    """The pair's certificates in force one after another, gaps filled with uncertified periods, in time order."""
    ordered = sorted(
        certs, key=lambda c: (_MIN if c.in_force_from_ns is None else c.in_force_from_ns, c.certificate_id)
    )
    out: list[Period] = []
    cursor: int | None = None  # end of the last period; None = open past (nothing placed yet, or open)
    placed = False
    for k, c in enumerate(ordered):
        start, end = c.in_force_from_ns, c.in_force_until_ns
        nxt = ordered[k + 1].in_force_from_ns if k + 1 < len(ordered) else None
        if nxt is not None and (end is None or nxt < end):
            end = nxt
        if placed and cursor is not None and start is not None and start < cursor:
            start = cursor  # the previous certificate was still in force (ended by this one's start)
        if start is not None and end is not None and end <= start:
            continue  # never in force on its own
        if start is not None and (not placed or (cursor is not None and start > cursor)):
            out.append(Period(None, cursor if placed else None, start))
        out.append(Period(c, start, end))
        cursor, placed = end, True
        if end is None:
            break  # in force to the end: later ones (same start) never took over
    if not placed:
        return [Period(None, None, None)]
    if cursor is not None:
        out.append(Period(None, cursor, None))
    return out
