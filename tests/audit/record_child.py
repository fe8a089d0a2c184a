"""A recorder process for the crash test: records synthetic broadcasts until killed (at most ``max_s``).

Run as ``python -m tests.audit.record_child OUT_DIR FLUSH_S RATE_HZ MAX_S``.
Each message's log time is the wall clock when it was handed to the
recorder, and its ``seq`` counts up from 0, so the parent can tell exactly
which messages came back.  Prints ``ready`` once recording.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from utm.audit import Recorder, RecorderConfig
from utm.wire import VehicleState, encode, keys


def main(out_dir: Path, flush_s: float, rate_hz: float, max_s: float) -> None:
    cfg = RecorderConfig(out_dir=out_dir, airspace="crash", flush_interval_s=flush_s, scene_rate_hz=0)
    with Recorder(cfg) as rec:
        print("ready", flush=True)
        start = time.monotonic()
        seq = 0
        while time.monotonic() - start < max_s:
            now = time.time_ns()
            s = VehicleState("v1", seq, now, 47.0, 8.0, 400.0, 1.0, 0.0, 0.0)
            rec.record(keys.state_key("crash", "op", "v1"), encode(s, validate=False), now, now)
            seq += 1
            time.sleep(1.0 / rate_hz)


if __name__ == "__main__":
    main(Path(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
