"""How many vehicle broadcasts per second the simulator produces and publishes on this (2-core) machine.

One run measures, side by side, on the same random swarm (``sim_agents.random_swarm``):

- ``engine``: the simulation alone (dynamics, noise, link, controllers with k-d tree neighbour search),
  counting delivered broadcasts — the baseline;
- ``encode``: engine + conversion to WGS84 wire states + JSON encoding, published on the in-memory bus
  with no subscriber (no transport);
- ``zenoh_per_vehicle``: one ``put`` per state on ``utm/v2/<airspace>/state/<operator>/<id>``;
- ``zenoh_batched``: one ``StateBatch`` per fleet and step on ``utm/v2/<airspace>/batch/<operator>/<fleet>``;

both Zenoh modes publish to a real Zenoh peer on loopback with a subscriber in a second process that
counts what it receives (so the two cores are the publisher and the subscriber).  Publishing is unpaced
(``--fast``), truth off; the ``*_validated`` runs keep the wire codec's self-check of every payload (what
``utm sim run`` does), the others turn it off to measure the transport.  Rates are states
per wall second of the publishing loop; the subscriber's count shows nothing was lost.

    .venv/bin/python bench/bench_sim.py                 # 10,000 vehicles, 2 s simulated at 10 Hz
    .venv/bin/python bench/bench_sim.py --n 2000 --duration 1

Results: ``bench/results/sim.json``.  Target (issue 3): 100,000 states/s batched.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from utm.loopback import free_port  # noqa: E402

AIRSPACE = "bench-sim"


def subscriber_main(endpoint: str, expect: int, timeout: float) -> None:
    """Second process: plain Zenoh peer, count samples and states until ``expect`` states or idle/timeout."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    counts = {"samples": 0, "states": 0, "bytes": 0, "first_ns": 0, "last_ns": 0}
    marker = b'"vehicle_id"'

    def on_sample(sample: zenoh.Sample) -> None:
        payload = sample.payload.to_bytes()
        now = time.time_ns()
        if not counts["first_ns"]:
            counts["first_ns"] = now
        counts["last_ns"] = now
        counts["samples"] += 1
        counts["bytes"] += len(payload)
        counts["states"] += payload.count(marker)

    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(f"utm/v2/{AIRSPACE}/**", on_sample)
        print("ready", flush=True)
        deadline = time.monotonic() + timeout
        last_seen, last_count = time.monotonic(), -1
        while time.monotonic() < deadline and counts["states"] < expect:
            time.sleep(0.05)
            if counts["states"] != last_count:
                last_seen, last_count = time.monotonic(), counts["states"]
            elif counts["states"] and time.monotonic() - last_seen > 5.0:
                break
        sub.undeclare()
    print(json.dumps(counts), flush=True)


def _swarm(n: int, duration: float, step: float, seed: int):  # type: ignore[no-untyped-def]
    from sim_agents.scenario import random_swarm
    from sim_agents.spec import AirspaceSpec

    side = (n / 4e-4) ** 0.5  # 400 vehicles per km^2 in a 100 m altitude band
    return random_swarm(
        n,
        ((0.0, side), (0.0, side), (50.0, 150.0)),
        seed,
        duration=duration,
        step=step,
        T_s=step,
        fleet_size=1000,
        airspace=AirspaceSpec(name=AIRSPACE, lat0=47.3977, lon0=8.5456, alt0=488.0),
    )


def bench_engine(spec: Any) -> dict[str, Any]:
    from sim_agents.engine import Engine

    engine = Engine(spec)
    t0 = time.perf_counter()
    states = sum(len(out.delivered) for out in engine.stream() if out.k >= 0)
    wall = time.perf_counter() - t0
    return {"states": states, "wall_s": wall, "states_per_s": states / wall}


def bench_encode(spec: Any, validate: bool, batch: bool) -> dict[str, Any]:
    from sim_agents.engine import Engine
    from sim_agents.runner import Pacing, ScenarioPublisher
    from utm.transport import InMemoryBus

    pub = ScenarioPublisher(
        Engine(spec), InMemoryBus(), epoch_ns=time.time_ns(), batch=batch, truth=False, validate=validate
    )
    stats = pub.run(Pacing(speed=None))
    return {
        "states": stats.states,
        "samples": stats.samples,
        "wall_s": stats.wall_s,
        "states_per_s": stats.states_per_s,
    }


def bench_zenoh(spec: Any, batch: bool, validate: bool, expect: int) -> dict[str, Any]:
    from sim_agents.engine import Engine
    from sim_agents.runner import Pacing, ScenarioPublisher
    from utm.transport import ZenohBus, build_config, open_session

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(build_config(listen=[endpoint])) as session:
        sub = subprocess.Popen(
            [sys.executable, __file__, "subscriber", endpoint, str(expect), "300"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert sub.stdout is not None
            if sub.stdout.readline().strip() != "ready":
                raise RuntimeError(f"subscriber did not start: {sub.stderr.read() if sub.stderr else ''}")
            pub = ScenarioPublisher(
                Engine(spec), ZenohBus(session), epoch_ns=time.time_ns(), batch=batch, truth=False, validate=validate
            )
            t_setup = time.perf_counter()
            if not pub.wait_for_subscribers(20.0):
                raise RuntimeError("no subscriber matched")
            if not batch:
                # Declare every per-vehicle publisher before the clock starts (a fleet gateway does it once).
                from utm.transport import Delivery

                for key in pub._state_keys:
                    pub._publisher(key, Delivery.MONITORED)
            setup = time.perf_counter() - t_setup
            stats = pub.run(Pacing(speed=None))
            pub.close()
            out, _err = sub.communicate(timeout=330)
        finally:
            if sub.poll() is None:
                sub.kill()  # our own child, by pid
                sub.wait(timeout=10)
    counts = json.loads(out.strip().splitlines()[-1])
    rx_wall = (counts["last_ns"] - counts["first_ns"]) / 1e9 if counts["states"] else 0.0
    return {
        "states": stats.states,
        "samples": stats.samples,
        "publish_wall_s": stats.wall_s,
        "states_per_s": stats.states_per_s,
        "setup_s": setup,
        "received_states": counts["states"],
        "received_samples": counts["samples"],
        "received_bytes": counts["bytes"],
        "receive_wall_s": rx_wall,
        "lost": stats.states - counts["states"],
    }


def main(argv: list[str] | None = None) -> int:
    args = argv if argv is not None else sys.argv[1:]
    if args and args[0] == "subscriber":
        subscriber_main(args[1], int(args[2]), float(args[3]))
        return 0
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=10_000, help="vehicles in the swarm")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds")
    parser.add_argument("--step", type=float, default=0.1, help="step = T_s (s): every vehicle broadcasts each step")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=3, help="repeats of each measurement (median reported)")
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "sim.json")
    opts = parser.parse_args(args)

    spec = _swarm(opts.n, opts.duration, opts.step, opts.seed)
    results: dict[str, Any] = {
        "benchmark": "bench_sim",
        "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "command": "python bench/bench_sim.py " + " ".join(args),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "load_avg": os.getloadavg()},
        "swarm": {
            "n": opts.n,
            "duration_s": opts.duration,
            "step_s": opts.step,
            "T_s": opts.step,
            "theta": 0.05,
            "tau_d": 0.2,
            "fleets": -(-opts.n // 1000),
            "seed": opts.seed,
        },
        "repeat": opts.repeat,
        "note": "states_per_s is the median over the repeats; 'all' lists every repeat. The machine is shared "
        "(see load_avg), so the spread is part of the result.",
        "target_batched_states_per_s": 100_000,
    }
    expect = bench_engine(spec)["states"]
    cases: list[tuple[str, Any]] = [
        ("engine", lambda: bench_engine(spec)),
        ("encode_per_vehicle", lambda: bench_encode(spec, False, batch=False)),
        ("encode_batched", lambda: bench_encode(spec, False, batch=True)),
        ("zenoh_per_vehicle", lambda: bench_zenoh(spec, batch=False, validate=False, expect=expect)),
        ("zenoh_batched", lambda: bench_zenoh(spec, batch=True, validate=False, expect=expect)),
        ("zenoh_batched_validated", lambda: bench_zenoh(spec, batch=True, validate=True, expect=expect)),
        ("zenoh_per_vehicle_validated", lambda: bench_zenoh(spec, batch=False, validate=True, expect=expect)),
    ]
    runs: dict[str, Any] = {}
    for name, fn in cases:
        samples = [fn() for _ in range(opts.repeat)]
        rates = sorted(r["states_per_s"] for r in samples)
        median = rates[len(rates) // 2]
        runs[name] = {**samples[-1], "states_per_s": median, "all_states_per_s": rates}
        lost = sum(r.get("lost", 0) for r in samples)
        extra = f"  lost {lost}" if "lost" in samples[-1] else ""
        print(f"{name:<28} {median:>12,.0f} states/s  (repeats {[round(r) for r in rates]}){extra}", flush=True)
    results["runs"] = runs
    results["target_met"] = runs["zenoh_batched"]["states_per_s"] >= 100_000
    results["target_met_validated"] = runs["zenoh_batched_validated"]["states_per_s"] >= 100_000
    results["machine"]["load_avg_after"] = os.getloadavg()
    opts.out.parent.mkdir(parents=True, exist_ok=True)
    opts.out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {opts.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
