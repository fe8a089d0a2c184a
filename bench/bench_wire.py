"""Benchmark: the wire's per-state costs that the monitor and the simulator pay on every broadcast.

- ENU conversions (utm.wire.geodesy, pymap3d on numpy arrays) for 100,000
  states: geodetic -> ENU (the monitor, every state), ENU -> geodetic (the
  simulator, every publish), and the velocity rotation.  Baselines in the
  same run: pymap3d called point by point (timed on a sample and scaled),
  and a flat-earth (equirectangular) approximation with its error at 50 km.
- JSON codec (utm.wire.codec, msgspec): encode with and without validation,
  decode, per VehicleState and as StateBatch of 1,000; baseline: the
  standard library's json (no validation at all).
- Transport (utm.transport over real Zenoh peers on 127.0.0.1, both sessions
  in this one process): pre-encoded states put one per sample on a state key
  vs. 1,000 per StateBatch sample, until the subscriber queue has them all.

    .venv/bin/python bench/bench_wire.py [--n 100000] [--repeat 3]

Writes bench/results/wire.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pymap3d

from utm.loopback import free_port
from utm.transport import ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import StateBatch, VehicleState, decode_batch, decode_state, encode, keys
from utm.wire.geodesy import EnuFrame

RESULTS = Path(__file__).parent / "results" / "wire.json"


def best(fn: Callable[[], Any], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def transport(state_payload: bytes, batch_payload: bytes, n_single: int, n_batches: int) -> dict[str, float]:
    """States/s through two Zenoh peer sessions on loopback: per-vehicle samples vs 1,000-state batches."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out: dict[str, float] = {}
    with open_session(build_config(listen=[endpoint])) as a, open_session(build_config(connect=[endpoint])) as b:
        sub = ZenohBus(b).subscribe(keys.airspace_all("bench"), capacity=2 * n_single)
        single = ZenohBus(a).publisher(keys.state_key("bench", "op", "uav-1"))
        batch = ZenohBus(a).publisher(keys.batch_key("bench", "op", "fleet"))
        if not (wait_for_subscribers(single, 10) and wait_for_subscribers(batch, 10)):
            raise SystemExit("no subscriber matched")
        for name, pub, payload, count, per_sample in (
            ("per_vehicle", single, state_payload, n_single, 1),
            ("batch1000", batch, batch_payload, n_batches, 1000),
        ):
            t0 = time.perf_counter()
            for _ in range(count):
                pub.put(payload)
            got = 0
            while got < count and time.perf_counter() - t0 < 60:
                chunk = sub.drain()
                got += len(chunk)
                if not chunk:
                    time.sleep(0.0005)
            out[f"{name}_states_per_s"] = count * per_sample / (time.perf_counter() - t0)
            out[f"{name}_received"] = got
        out["subscriber_dropped"] = sub.dropped
        sub.close()
        single.close()
        batch.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--scalar-sample", type=int, default=2_000)
    args = parser.parse_args()
    n = args.n

    frame = EnuFrame(47.3977, 8.5456, 488.0)
    rng = np.random.default_rng(7)
    enu = np.column_stack((rng.uniform(-50e3, 50e3, n), rng.uniform(-50e3, 50e3, n), rng.uniform(0, 3000, n)))
    lat, lon, alt = frame.to_geodetic(enu)
    v = rng.normal(0.0, 15.0, (n, 3))

    geo = {
        "to_enu_s": best(lambda: frame.to_enu(lat, lon, alt), args.repeat),
        "to_geodetic_s": best(lambda: frame.to_geodetic(enu), args.repeat),
        "velocity_to_enu_s": best(lambda: frame.velocity_to_enu(lat, lon, v), args.repeat),
    }
    k = min(args.scalar_sample, n)
    t0 = time.perf_counter()
    for i in range(k):
        pymap3d.geodetic2enu(float(lat[i]), float(lon[i]), float(alt[i]), frame.lat0, frame.lon0, frame.alt0)
    geo["baseline_scalar_to_enu_s_scaled"] = (time.perf_counter() - t0) / k * n

    def flat() -> np.ndarray:
        r = 6_371_000.0
        return np.column_stack(
            (
                np.radians(lon - frame.lon0) * r * np.cos(np.radians(frame.lat0)),
                np.radians(lat - frame.lat0) * r,
                alt - frame.alt0,
            )
        )

    geo["baseline_flat_earth_s"] = best(flat, args.repeat)
    geo["flat_earth_max_error_m_within_50km"] = float(np.max(np.linalg.norm(flat() - enu, axis=1)))
    geo["round_trip_max_error_m"] = float(np.max(np.linalg.norm(frame.to_enu(lat, lon, alt) - enu, axis=1)))

    now = time.time_ns()
    states = [
        VehicleState(f"uav-{i}", i, now, float(lat[i]), float(lon[i]), float(alt[i]), *map(float, v[i]), "HA3m")
        for i in range(n)
    ]
    payloads = [encode(s) for s in states]
    batches = [StateBatch(fleet="f", states=states[i : i + 1000]) for i in range(0, n, 1000)]
    batch_payloads = [encode(b) for b in batches]
    docs = [json.loads(p) for p in payloads]
    codec = {
        "encode_validated_s": best(lambda: [encode(s) for s in states], args.repeat),
        "encode_unvalidated_s": best(lambda: [encode(s, validate=False) for s in states], args.repeat),
        "decode_state_s": best(lambda: [decode_state(p) for p in payloads], args.repeat),
        "encode_batch1000_validated_s": best(lambda: [encode(b) for b in batches], args.repeat),
        "decode_batch1000_s": best(lambda: [decode_batch(p) for p in batch_payloads], args.repeat),
        "baseline_stdlib_json_dumps_s": best(lambda: [json.dumps(d).encode() for d in docs], args.repeat),
        "baseline_stdlib_json_loads_s": best(lambda: [json.loads(p) for p in payloads], args.repeat),
        "bytes_per_state": len(payloads[0]),
    }
    wire = transport(payloads[0], batch_payloads[0], n_single=min(n, 50_000), n_batches=max(1, n // 1000))
    result = {
        "n_states": n,
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "geodesy": geo,
        "codec": codec,
        "transport_loopback": wire,
        "states_per_s": {
            "to_enu": n / geo["to_enu_s"],
            "decode_state": n / codec["decode_state_s"],
            "decode_batch1000": n / codec["decode_batch1000_s"],
            "encode_batch1000_validated": n / codec["encode_batch1000_validated_s"],
        },
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
