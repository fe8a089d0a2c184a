"""Benchmark: does the live page keep up in a real browser with N vehicles streamed at 10 Hz?

Starts ``utm serve`` (API, monitor, page) on loopback, publishes N vehicles
over real Zenoh as ``StateBatch`` samples at 10 Hz (a grid 150 m apart,
each on its own straight course, so the monitor has tracks but few
conflicts), opens the page in Debian's headless chromium (playwright-core,
``tests/web/node/perf.mjs``) with an auditor key and measures, over
``--seconds``: animation-frame intervals (p50/p95/max), long tasks (> 50 ms,
the browser's "frozen" signal), frames received per second.  The **baseline**
is the same page in the same run with no traffic (N = 0).

    .venv/bin/python bench/bench_web_browser.py [--n 0 1000 3000 10000] [--seconds 10]

Needs chromium and Node.js (as the browser test); writes bench/results/web_browser.json.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from _common import machine, write_results  # noqa: E402  (bench/ is on sys.path when a script runs)

from tests.web.test_browser_e2e import NODE_DIR, _free_port  # noqa: E402  (the same helpers as the test)
from utm.settings import Settings  # noqa: E402
from utm.transport import Delivery, ZenohBus, open_session  # noqa: E402
from utm.wire import StateBatch, VehicleState, encode, keys  # noqa: E402
from utm.wire.geodesy import EnuFrame  # noqa: E402

RESULTS = ROOT / "bench" / "results" / "web_browser.json"
UTM = str(Path(sys.executable).with_name("utm"))
LAT0, LON0, ALT0 = 47.3977, 8.5456, 488.0


def _driver() -> Path:
    import hashlib

    lock = (NODE_DIR / "package-lock.json").read_bytes()
    target = Path.home() / ".cache" / "utm" / "web-node" / hashlib.sha256(lock).hexdigest()[:16]
    target.mkdir(parents=True, exist_ok=True)
    for name in ("package.json", "package-lock.json", "perf.mjs"):
        shutil.copy(NODE_DIR / name, target / name)
    if not (target / "node_modules" / "playwright-core").exists():
        subprocess.run(["npm", "ci", "--no-audit", "--no-fund", "--ignore-scripts"], cwd=target, check=True)
    return target


def _publish(zenoh_endpoint: str, n: int, stop: threading.Event) -> None:
    frame = EnuFrame(LAT0, LON0, ALT0)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 150.0
    grid -= grid.mean(axis=0)
    rng = np.random.default_rng(3)
    heading = rng.uniform(0, 2 * np.pi, n)
    vel = np.column_stack([5 * np.cos(heading), 5 * np.sin(heading), np.zeros(n)])
    ids = [f"v{k:05d}" for k in range(n)]
    settings = Settings(zenoh_connect=[zenoh_endpoint])
    with open_session(settings) as session:
        pub = ZenohBus(session).publisher(keys.batch_key("default", "op", "bench"), Delivery.MONITORED)
        t0 = time.monotonic()
        seq = 0
        while not stop.is_set():
            t = seq * 0.1
            pos = np.column_stack([grid + vel[:, :2] * t, np.full(n, 100.0)])
            lat, lon, alt = frame.to_geodetic(pos)
            v_local = frame.velocity_from_enu(lat, lon, vel)
            now = time.time_ns()
            states = [
                VehicleState(i, seq, now, float(a), float(o), float(h), float(ve[0]), float(ve[1]), float(ve[2]))
                for i, a, o, h, ve in zip(ids, lat, lon, alt, v_local, strict=True)
            ]
            pub.put(encode(StateBatch("bench", states), validate=False))
            seq += 1
            stop.wait(max(0.0, t0 + seq * 0.1 - time.monotonic()))
        pub.close()


def run(n: int, seconds: float, driver: Path, tmp: Path) -> dict[str, Any]:
    zenoh = f"tcp/127.0.0.1:{_free_port()}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("UTM_")} | {
        "UTM_DATA_DIR": str(tmp / f"n{n}"),
        "UTM_BUS_DEV": "1",
    }
    key = subprocess.run(
        [UTM, "keys", "create", "--role", "auditor"], env=env, capture_output=True, text=True, check=True
    ).stdout.strip()
    port = _free_port()
    log = (tmp / f"serve-{n}.log").open("wb")
    serve = subprocess.Popen(
        [UTM, "serve", "--port", str(port)],
        env=env | {"UTM_ZENOH_LISTEN": json.dumps([zenoh])},
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    stop = threading.Event()
    publisher = threading.Thread(target=_publish, args=(zenoh, n, stop), daemon=True)
    try:
        for _ in range(300):
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                time.sleep(0.2)
        if n:
            publisher.start()
            time.sleep(2)
        shot = ROOT / "test-artifacts" / "web" / f"perf-{n}.png"
        shot.parent.mkdir(parents=True, exist_ok=True)
        done = subprocess.run(
            ["node", "perf.mjs", f"http://127.0.0.1:{port}/", str(seconds), str(shot)],
            cwd=driver,
            input=key,
            capture_output=True,
            text=True,
            timeout=seconds + 90,
        )
        result = json.loads(done.stdout.strip().splitlines()[-1])
    finally:
        stop.set()
        if publisher.is_alive():
            publisher.join(timeout=10)
        serve.send_signal(signal.SIGINT)
        try:
            serve.wait(timeout=30)
        except subprocess.TimeoutExpired:
            serve.kill()
        log.close()
    if not result.get("ok"):
        raise RuntimeError(result.get("error"))
    r = result["result"]
    r["n_published"] = n
    r["frames_per_s"] = r["frames_received"] / r["seconds"]
    return dict(r)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[0, 1000, 3000])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    driver = _driver()
    load_before = list(os.getloadavg())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.n:
            row = run(n, args.seconds, driver, Path(tmp))
            rows.append(row)
            print(
                f"N={n:>6}: shown {row['vehicles']:>6}, {row['frames_per_s']:.1f} frames/s, rAF p50 "
                f"{row['raf_p50_ms']:.1f} ms p95 {row['raf_p95_ms']:.1f} ms max {row['raf_max_ms']:.1f} ms, "
                f"long tasks {row['long_tasks']} (max {row['long_task_max_ms']:.0f} ms)"
            )
    doc = {
        "benchmark": "live page in headless chromium: animation frames and long tasks while N vehicles stream at 10 Hz",
        "baseline": "n_published = 0: the same page, same run, no traffic",
        "machine": machine(load_before),
        "results": rows,
    }
    write_results(args.out, doc)


if __name__ == "__main__":
    main()
