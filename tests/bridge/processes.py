"""A bridge command as our own child process beside a plain Zenoh peer that listens (the bridge connects to it).

The end-to-end tests check what reaches that peer against ``schemas/`` (the files, not the Python types).
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
from collections.abc import Iterator
from pathlib import Path

import jsonschema
import zenoh

ROOT = Path(__file__).resolve().parents[2]


def schema_validator(name: str) -> jsonschema.Draft202012Validator:
    """A validator for ``schemas/<name>``."""
    return jsonschema.Draft202012Validator(json.loads((ROOT / "schemas" / name).read_text(encoding="utf-8")))


def listening_peer(*endpoints: str) -> zenoh.Config:
    """A peer without scouting that listens on ``endpoints``."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(endpoints)))
    return conf


@contextlib.contextmanager
def running(cmd: list[str]) -> Iterator[subprocess.Popen[bytes]]:
    """``cmd`` started in the repository; killed (our own child, by pid) if the block leaves it running."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def interrupt(proc: subprocess.Popen[bytes]) -> str:
    """Ctrl-C to our own child (by pid), which stops cleanly and prints its summary; its stderr."""
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)
    return err.decode()
