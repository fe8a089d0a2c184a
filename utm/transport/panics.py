"""Notice a Rust panic inside Zenoh in this process: Rust's panic hook writes ``thread '<name>' panicked at
<file>:<line>`` to file descriptor 2, whichever thread panicked, and nothing else tells Python.

A panic inside a Zenoh router kills one of its tasks and poisons the lock it held: seen after ACL reloads
under load (``bench/bench_router_reload.py``, ``docs/deployment.md``), states still crossed that router while
alerts and liveliness tokens no longer did, so no probe through the router's own session could see it
(:mod:`utm.transport.probe` sees the other case, a router that routes nothing).  :class:`PanicWatch` puts
a pipe in front of descriptor 2: a thread copies everything on to the real standard error and calls
``on_panic(line)`` at the first panic line; nothing written before the process ends is lost.
"""

from __future__ import annotations

import atexit
import os
import re
import sys
import threading
from collections.abc import Callable

__all__ = ["PANIC_LINE", "PanicWatch"]

PANIC_LINE = re.compile(rb"thread '[^']*'(?: \(\d+\))? panicked at [^\n]*")
"""The first line of Rust's default panic message (the thread's id in parentheses since Rust 1.87)."""


class PanicWatch:
    """Descriptor 2 through a pipe, a daemon thread copying it on to the real standard error and calling
    ``on_panic(line)`` (once) at the first panic line; :meth:`close` (also at interpreter exit) puts the real
    standard error back and waits until everything written before has been copied."""

    def __init__(self, on_panic: Callable[[str], None]) -> None:
        self._on_panic = on_panic
        read_end, write_end = os.pipe()
        self._real = os.dup(2)
        os.dup2(write_end, 2)
        os.close(write_end)
        self._thread = threading.Thread(target=self._pump, args=(read_end,), name="panic-watch", daemon=True)
        self._thread.start()
        self._closed = False
        atexit.register(self.close)

    def _pump(self, read_end: int) -> None:
        tail = b""  # a panic line split across two reads is still seen
        seen = False
        while chunk := os.read(read_end, 65536):
            os.write(self._real, chunk)
            if seen:
                continue
            tail = (tail + chunk)[-8192:]
            found = PANIC_LINE.search(tail)
            if found and tail.find(b"\n", found.end()) != -1:  # the whole line is in
                seen = True
                self._on_panic(found.group().decode(errors="replace"))
        os.close(read_end)

    def close(self, timeout: float = 2.0) -> None:
        """The real standard error on descriptor 2 again (the pipe ends), after the thread copied what was in it."""
        if self._closed:
            return
        self._closed = True
        sys.stderr.flush()
        os.dup2(self._real, 2)  # closes the pipe's only write end: the thread reads to its end and stops
        self._thread.join(timeout)
