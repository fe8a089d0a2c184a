"""A hung worker (SIGSTOP: its connection stays open, nothing is sent) loses its token after its lease.

The worker here is a small process with the worker's session configuration (:func:`with_lease`) and its
liveliness token, not a whole ``utm monitor --worker`` (``bench/bench_worker_lease.py`` runs that); the
router is a Zenoh session in router mode in this process, on loopback.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from tests.transport.loopback import free_port
from utm.monitor.workers import with_lease
from utm.transport import build_config, open_session
from utm.wire import keys

pytestmark = pytest.mark.integration

WORKER = """
import sys, time
from utm.monitor.workers import with_lease
from utm.transport import build_config, open_session
from utm.wire import keys
with open_session(with_lease(build_config(mode="client", connect=[sys.argv[1]]), float(sys.argv[2]))) as s:
    token = s.liveliness().declare_token(keys.worker_token("lease", "w1"))
    time.sleep(60)
"""


def test_with_lease_refuses_a_lease_that_is_no_duration() -> None:
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="lease"):
            with_lease(zenoh.Config(), bad)


@pytest.mark.parametrize("lease", [0.5])
def test_a_stopped_workers_token_is_withdrawn_after_its_lease(lease: float) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    events: list[tuple[float, zenoh.SampleKind]] = []
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        with lock:
            events.append((time.monotonic(), sample.kind))

    with (
        open_session(build_config(mode="router", listen=[endpoint])),
        open_session(build_config(mode="client", connect=[endpoint])) as watcher,
    ):
        watcher.liveliness().declare_subscriber(keys.worker_token("lease", "w1"), on, history=True)
        proc = subprocess.Popen([sys.executable, "-c", WORKER, endpoint, str(lease)])
        try:
            deadline = time.monotonic() + 30
            while not events and time.monotonic() < deadline:
                time.sleep(0.01)
            assert events and events[0][1] == zenoh.SampleKind.PUT, "the worker's token never appeared"
            time.sleep(2 * lease)  # alive and sending keep-alives: the token stays
            assert len(events) == 1
            t_stop = time.monotonic()
            proc.send_signal(signal.SIGSTOP)
            while len(events) < 2 and time.monotonic() < t_stop + 10:
                time.sleep(0.01)
            assert len(events) == 2 and events[1][1] == zenoh.SampleKind.DELETE, "the token outlived the hang"
            withdrawn = events[1][0] - t_stop
            print(f"token withdrawn {withdrawn:.2f} s after SIGSTOP (lease {lease} s)")
            assert withdrawn < lease + 1.0
        finally:
            proc.send_signal(signal.SIGCONT)
            proc.kill()  # our own child, by pid
            proc.wait(timeout=10)
