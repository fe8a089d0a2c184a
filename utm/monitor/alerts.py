"""Per-pair conflict state with hysteresis, and the alert events emitted on each transition.

States of a directed pair: ``clear`` < ``advisory`` < ``violation`` (judged
pairs) and ``uncertified`` (no radius applies).  Thresholds with
``R = r_s + r_o``:

- enter violation: ``||e_o|| < R``; enter advisory: ``||e_o|| < A = R (1 + advisory_frac) + advisory_m``;
- leave a level only when ``||e_o|| >= T + max(hysteresis_m, hysteresis_frac T)`` for that
  level's entry threshold ``T`` and the pair has been ``min_dwell_s`` in its state;
- uncertified: enter below ``uncertified_proximity_m``, leave with the same hysteresis.

Escalation is never delayed.  Only non-clear pairs are stored (sorted
int64 keys), so memory follows the number of open conflicts, not N^2.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from utm.monitor.config import MonitorConfig
from utm.monitor.evaluate import PairEvaluation

__all__ = ["ADVISORY", "CLEAR", "KIND_NAMES", "UNCERTIFIED", "VIOLATION", "AlertEvent", "ConflictStates", "alert_id"]

CLEAR, ADVISORY, VIOLATION, UNCERTIFIED = 0, 1, 2, 3
KIND_NAMES = {CLEAR: "clear", ADVISORY: "advisory", VIOLATION: "violation", UNCERTIFIED: "uncertified"}

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class AlertEvent:
    """One alert as the engine emits it (converted to :class:`utm.wire` ``Alert`` at the boundary).

    ``radius`` is ``r_s + r_o`` (m) judged against, ``None`` if no radius
    applies; ages are ``eval_time - send_time`` of each estimate (s).  For
    ``assumption_violated``: which ``assumption`` (loss, delay, stale), the
    ``measured`` value and the ``certified`` bound (fraction, or s).
    ``uncertainty_policy`` is the certificate's, when its bounds came from
    source accuracy figures (:mod:`utm.wire.uncertainty`).
    """

    alert_id: str
    kind: str
    ownship_id: str
    obstacle_id: str
    e_o_norm: float | None
    radius: float | None
    r_s: float | None
    certificate_id: str | None
    ownship_data_age_s: float | None
    obstacle_data_age_s: float | None
    eval_time_ns: int
    detail: str = ""
    assumption: str | None = None
    measured: float | None = None
    certified: float | None = None
    uncertainty_policy: str | None = None


def alert_id(kind: str, ownship_id: str, obstacle_id: str, eval_time_ns: int, extra: str = "") -> str:
    """Deterministic id: the same inputs replayed through a fresh monitor give the same ids."""
    text = f"{kind}|{ownship_id}|{obstacle_id}|{eval_time_ns}|{extra}"
    return hashlib.blake2s(text.encode(), digest_size=12).hexdigest()


def thresholds(radius: FloatArray, cfg: MonitorConfig) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Entry and exit thresholds (m): violation enter/exit, advisory enter/exit."""
    adv = radius * (1.0 + cfg.advisory_frac) + cfg.advisory_m
    v_exit = radius + np.maximum(cfg.hysteresis_m, cfg.hysteresis_frac * radius)
    a_exit = adv + np.maximum(cfg.hysteresis_m, cfg.hysteresis_frac * adv)
    return radius, v_exit, adv, a_exit


def proximity_exit(cfg: MonitorConfig) -> float:
    p = cfg.uncertified_proximity_m
    return p + max(cfg.hysteresis_m, cfg.hysteresis_frac * p)


@dataclass(frozen=True)
class Transition:
    """Indices into the evaluated pairs whose state changed, with old and new state codes."""

    index: npt.NDArray[np.intp]
    old: npt.NDArray[np.int8]
    new: npt.NDArray[np.int8]
    expired_key: npt.NDArray[np.int64]
    expired_state: npt.NDArray[np.int8]


class ConflictStates:
    """Non-clear directed pairs: sorted keys with state code and entry time."""

    def __init__(self) -> None:
        self.key = np.zeros(0, dtype=np.int64)
        self.state = np.zeros(0, dtype=np.int8)
        self.since_ns = np.zeros(0, dtype=np.int64)

    def __len__(self) -> int:
        return int(self.key.size)

    def previous(self, keys: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.int8], npt.NDArray[np.int64]]:
        """Stored state and entry time for ``keys`` (clear, 0 where not stored)."""
        if self.key.size == 0:
            return np.zeros(keys.size, dtype=np.int8), np.zeros(keys.size, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self.key, keys), self.key.size - 1)
        hit = self.key[pos] == keys
        return np.where(hit, self.state[pos], CLEAR).astype(np.int8), np.where(hit, self.since_ns[pos], 0)

    def step(self, ev: PairEvaluation, now_ns: int, cfg: MonitorConfig) -> Transition:
        """Apply one cycle's evaluation of **every** pair that is a candidate or was open.

        ``ev.key`` must be sorted and unique.

        Stored pairs absent from ``ev`` become clear (the caller includes every
        open pair it can still evaluate, so absence means its tracks expired).
        """
        prev, since = self.previous(ev.key)
        e = ev.e_norm
        r_enter, r_exit, a_enter, a_exit = thresholds(np.where(ev.judged, ev.radius, 0.0), cfg)
        entry = np.where(e < r_enter, VIOLATION, np.where(e < a_enter, ADVISORY, CLEAR)).astype(np.int8)
        held = np.where(e < r_exit, VIOLATION, np.where(e < a_exit, ADVISORY, CLEAR)).astype(np.int8)
        dwell_ok = (now_ns - since) >= int(cfg.min_dwell_s * 1e9)

        judged_prev_levels = ev.judged & (prev != UNCERTIFIED)
        down = np.maximum(entry, np.minimum(prev, held))
        new_j = np.where(entry >= prev, entry, np.where(dwell_ok, down, prev))
        new_j = np.where(judged_prev_levels, new_j, entry)

        p_enter, p_exit = cfg.uncertified_proximity_m, proximity_exit(cfg)
        new_u = np.where(
            e < p_enter,
            UNCERTIFIED,
            np.where((prev == UNCERTIFIED) & ((e < p_exit) | ~dwell_ok), UNCERTIFIED, CLEAR),
        )
        new = np.where(ev.judged, new_j, new_u).astype(np.int8)

        changed = np.flatnonzero(new != prev)
        # pairs stored but not evaluated: their tracks expired, so they clear
        if ev.key.size:  # ev.key is sorted (the engine evaluates pairs in key order)
            at = np.minimum(np.searchsorted(ev.key, self.key), ev.key.size - 1)
            gone = ev.key[at] != self.key
        else:
            gone = np.ones(self.key.size, dtype=bool)
        expired_key, expired_state = self.key[gone], self.state[gone]
        keep = new != CLEAR
        new_since = np.where(new != prev, now_ns, since)
        self.key = ev.key[keep]
        self.state = new[keep]
        self.since_ns = new_since[keep]
        return Transition(
            index=changed.astype(np.intp),
            old=prev[changed],
            new=new[changed],
            expired_key=expired_key,
            expired_state=expired_state,
        )

    def restore(self, key: npt.NDArray[np.int64], state: npt.NDArray[np.int8], since_ns: npt.NDArray[np.int64]) -> None:
        """Replace the stored open pairs (used when track rows are renumbered)."""
        order = np.argsort(key, kind="stable")
        self.key, self.state, self.since_ns = key[order], state[order].astype(np.int8), since_ns[order]
