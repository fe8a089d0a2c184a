"""PanicWatch, in a process of its own (it takes over descriptor 2): everything written to standard error
still arrives, in order, up to the exit, and the first Rust panic line, even split across two writes, is
reported once."""

from __future__ import annotations

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    r"""
    import os, sys, time
    from utm.transport.panics import PanicWatch

    PanicWatch(lambda line: print("SEEN", line, flush=True))
    os.write(2, b"a log line that says the word panicked at the end, not Rust's\n")
    print("python's own stderr", file=sys.stderr, flush=True)
    os.write(2, b"thread 'net-0' (8730) panick")
    time.sleep(0.2)
    os.write(2, b"ed at zenoh/src/net/routing/dispatcher/face.rs:731:25:\nPoisonError\n")
    os.write(2, b"thread 'rx-1' panicked at zenoh/src/net/primitives/demux.rs:70:27:\n")  # a second one
    os.write(2, b"the last line, right before the exit\n")  # copied before the process ends
    """
)


def test_a_split_panic_line_is_seen_once_and_standard_error_passes_on_whole() -> None:
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "SEEN thread 'net-0' (8730) panicked at zenoh/src/net/routing/dispatcher/face.rs:731:25:"
    ]
    assert done.stderr == (
        "a log line that says the word panicked at the end, not Rust's\n"
        "python's own stderr\n"
        "thread 'net-0' (8730) panicked at zenoh/src/net/routing/dispatcher/face.rs:731:25:\nPoisonError\n"
        "thread 'rx-1' panicked at zenoh/src/net/primitives/demux.rs:70:27:\n"
        "the last line, right before the exit\n"
    )
