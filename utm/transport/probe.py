"""Is a Zenoh session still routing?  A put on a key that only the session itself hears must come back.

Why a router needs it (``docs/deployment.md``, "When a router's Zenoh panics"): a panic inside Zenoh's
routing (seen after ACL reloads under load, like eclipse-zenoh/zenoh#2624) kills one of its threads and
poisons its routing tables' lock, while the process stays up, listening, and routes nothing.  Every later
call into those tables panics too, which PyO3 raises in Python as ``PanicException`` (a
:class:`BaseException`, not an :class:`Exception`).  So :meth:`RoutingProbe.check` puts a numbered sample
on ``@utm/probe/<zid>`` and waits for its own subscriber to hear that number: a ``ZError``, a
``PanicException`` or silence past ``timeout_s`` means the session no longer routes, and ``utm router``
exits so that its supervisor (``Restart=always``, :mod:`utm.cluster`) starts it again.
"""

from __future__ import annotations

import threading
from typing import Any

import zenoh

__all__ = ["RoutingProbe"]


class RoutingProbe:
    """A loopback subscriber and put on ``@utm/probe/<zid>`` (no other session declares that key)."""

    def __init__(self, session: zenoh.Session, timeout_s: float = 5.0) -> None:
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s}")
        self.timeout_s = timeout_s
        self._session = session
        self._key = f"@utm/probe/{session.zid()}"
        self._sent = 0
        self._heard = threading.Event()
        self._subscriber = session.declare_subscriber(self._key, self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        if bytes(sample.payload.to_bytes()) == str(self._sent).encode():
            self._heard.set()  # this probe's sample, not a late one of an earlier probe

    def check(self) -> str | None:
        """``None`` while the session routes; otherwise why it does not (one line, for the log)."""
        self._sent += 1
        self._heard.clear()
        try:
            self._session.put(self._key, str(self._sent).encode())
        except zenoh.ZError as exc:
            return f"its put failed: {exc}"
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # PyO3's PanicException: Zenoh panicked under the call
            return f"Zenoh panicked under its put: {type(exc).__name__}: {exc}"
        if not self._heard.wait(self.timeout_s):
            return f"its own put on {self._key} did not come back within {self.timeout_s:g} s"
        return None
