"""Open conflicts across a monitor restart: persisted on change, reconciled after the restart.

Policy "persist and reconcile": the set of open pair states is written to a
small JSON file whenever it changes (atomically: write, then rename).  A
restarted monitor reads it, rebuilds its tracks from the next broadcasts and
announces every conflict it finds again as a fresh transition; each pair
that was open before and is not found again within ``grace_s`` gets an
explicit ``clear`` saying so.  No open conflict disappears silently.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable
from pathlib import Path

from utm.monitor.alerts import AlertEvent
from utm.monitor.convert import explicit_clear
from utm.wire import Alert

__all__ = ["OpenConflictStore"]

logger = logging.getLogger(__name__)


class OpenConflictStore:
    """The state file of one monitor (``path = None``: nothing persisted, nothing reconciled)."""

    def __init__(self, path: Path | None, grace_s: float) -> None:
        self.path = path
        self.grace_s = grace_s
        self._saved: set[tuple[str, str, str]] = set()
        self._pending: dict[tuple[str, str], dict[str, str]] = {}
        self._deadline = 0

    def save(self, open_now: Iterable[AlertEvent]) -> None:
        """Write the open pairs if they differ from what the file holds."""
        if self.path is None:
            return
        current = {(a.ownship_id, a.obstacle_id, a.kind) for a in open_now}
        if current == self._saved:
            return
        doc = {"open": [{"ownship_id": o, "obstacle_id": b, "kind": k} for o, b, k in sorted(current)]}
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        tmp.write_text(json.dumps(doc, indent=1))
        os.replace(tmp, self.path)
        self._saved = current

    def restore(self, now_ns: int) -> None:
        """Read what was open before this start; reconcile within ``grace_s`` of ``now_ns``."""
        if self.path is None or not self.path.exists():
            return
        try:
            doc = json.loads(self.path.read_text())
            items = {(d["ownship_id"], d["obstacle_id"]): d for d in doc.get("open", [])}
        except (OSError, ValueError, KeyError, TypeError):
            logger.exception("could not read the monitor state file %s; starting without it", self.path)
            return
        self._pending = items
        self._deadline = now_ns + int(self.grace_s * 1e9)
        logger.info("restart: %d conflicts were open; re-announcing those found again", len(items))

    def reconcile(self, open_now: Iterable[AlertEvent], now_ns: int) -> list[Alert]:
        """``clear`` alerts for pairs open before the restart and not found again by the deadline."""
        if not self._pending:
            return []
        for a in open_now:
            self._pending.pop((a.ownship_id, a.obstacle_id), None)
        if now_ns < self._deadline:
            return []
        out = [
            explicit_clear(
                own,
                obs,
                now_ns,
                "restart",
                f"{d.get('kind', 'conflict')} open before a monitor restart was not found again "
                f"within {self.grace_s:g} s",
            )
            for (own, obs), d in sorted(self._pending.items())
        ]
        self._pending = {}
        return out
