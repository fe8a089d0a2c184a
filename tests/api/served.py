"""A real service on a free loopback port, bounded in time: uvicorn in a thread of the test process, or
``utm serve`` as its own process."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

import httpx
import uvicorn
from fastapi import FastAPI

from utm.loopback import free_port

UTM = str(Path(sys.executable).with_name("utm"))


@contextmanager
def serving(app: FastAPI, *, timeout: float = 30.0) -> Iterator[str]:
    """``http://127.0.0.1:<port>`` while uvicorn serves ``app`` (lifespan included); stopped on the way out."""
    port = free_port()
    config = uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on")
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name=f"uvicorn-{port}", daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            server.should_exit = True
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout)


@contextmanager
def serve_process(
    env: Mapping[str, str], log_path: Path, *, timeout: float = 30.0, args: Sequence[str] = ()
) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """``(base URL, process)`` while ``utm serve`` runs as its own process, once ``/healthz`` answers.

    Its output goes to ``log_path``. On the way out it gets SIGINT (and is killed after 20 s), so after the
    block ``process.returncode`` is its exit code.
    """
    port = free_port()
    with log_path.open("wb") as log:
        proc = subprocess.Popen(
            [UTM, "serve", "--port", str(port), *args], env=dict(env), stdout=log, stderr=subprocess.STDOUT
        )
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + timeout
            while True:
                assert proc.poll() is None, log_path.read_text()
                try:
                    httpx.get(f"{base}/healthz", timeout=1)
                    break
                except httpx.TransportError:
                    assert time.monotonic() < deadline, "utm serve did not come up"
                    time.sleep(0.1)
            yield base, proc
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
