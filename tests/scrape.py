"""Scraping Prometheus metrics in tests: prometheus-client's own parser, and processes that serve them.

:func:`metrics_process` starts a command that takes ``--metrics-port 0`` and
waits for the ``metrics on URL`` line it prints; :func:`scrape_until` polls
that URL until a condition holds (bounded in time; the condition is then
asserted by the caller).
"""

from __future__ import annotations

import contextlib
import queue
import re
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import httpx
from prometheus_client.parser import text_string_to_metric_families

__all__ = ["metrics_process", "sample", "samples", "scrape_until", "types"]

ROOT = Path(__file__).resolve().parents[1]


def samples(text: str) -> dict[tuple[str, frozenset[tuple[str, str]]], float]:
    """Every sample: ``(name, labels) -> value``."""
    out = {}
    for fam in text_string_to_metric_families(text):
        for s in fam.samples:
            out[(s.name, frozenset(s.labels.items()))] = s.value
    return out


def sample(text: str, name: str, /, **labels: str) -> float | None:
    """The value of one sample, ``None`` if absent."""
    return samples(text).get((name, frozenset(labels.items())))


def types(text: str) -> dict[str, str]:
    """Family name -> type (``counter``, ``gauge``, ``histogram``...)."""
    return {fam.name: fam.type for fam in text_string_to_metric_families(text)}


def scrape_until(url: str, done: Callable[[str], bool], timeout_s: float = 30.0) -> str:
    """GET ``url`` until ``done(text)`` or ``timeout_s``; the last text (the caller asserts on it)."""
    deadline = time.monotonic() + timeout_s
    while True:
        text = httpx.get(url, timeout=5).text
        if done(text) or time.monotonic() > deadline:
            return text
        time.sleep(0.05)


@contextlib.contextmanager
def metrics_process(
    cmd: list[str], env: Mapping[str, str] | None = None
) -> Iterator[tuple[subprocess.Popen[bytes], str, list[str]]]:
    """Start ``cmd`` (ours, ended by its pid with SIGINT), yield it, its metrics URL and its stderr lines.

    The stderr lines after the URL are added when the block ends.
    """
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    lines: queue.Queue[str] = queue.Queue()
    seen: list[str] = []

    def read() -> None:
        assert proc.stderr is not None
        for raw in proc.stderr:
            lines.put(raw.decode(errors="replace"))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        url = None
        deadline = time.monotonic() + 30
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            with contextlib.suppress(queue.Empty):
                seen.append(lines.get(timeout=0.5))
                m = re.search(r"metrics on (http://\S+)", seen[-1])
                url = m.group(1) if m else None
        assert url is not None, "".join(seen)
        yield proc, url, seen
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        reader.join(timeout=10)
        if proc.stderr is not None:
            proc.stderr.close()
        while not lines.empty():
            seen.append(lines.get())
