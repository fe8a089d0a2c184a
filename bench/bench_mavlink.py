"""Benchmark: the MAVLink bridge's decode rate and its source-stamp -> published latency.

- Decode rate: a ``.tlog`` of ``--vehicles`` systems at 10 Hz (``GPS_RAW_INT`` +
  ``GLOBAL_POSITION_INT`` per tick, one ``SYSTEM_TIME`` each), ``--messages`` in
  all, written with pymavlink's own encoder.  Baseline in the same run:
  pymavlink's reader alone (``mavlogfile.recv_msg`` until the end, no bridge).
  Then the bridge into the in-memory bus (decode, map, validate, encode), and
  into a real Zenoh peer session with a subscriber session in this process.
  Runs are interleaved and the best of ``--repeat`` kept (the machine is shared).
- Latency: ``utm bridge mavlink udpin:...`` in its own process, this process
  sending ``UTM_GLOBAL_POSITION`` datagrams stamped with the UTC time in µs
  (``TIME_VALID``) at ``--rate`` Hz for ``--seconds`` and receiving the
  states on Zenoh: receive time minus ``send_time_ns``.  Baseline in the same
  run: the same datagrams to a UDP socket of this process (the loopback floor).

    .venv/bin/python bench/bench_mavlink.py [--messages 40000] [--vehicles 10] [--seconds 10]

Writes bench/results/mavlink.json.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from _common import latency_percentiles_ms, machine, write_results  # bench/ is on sys.path when a script runs
from pymavlink.dialects.v20 import ardupilotmega as mav2

from utm.bridge.mavlink import open_source, run_bridge
from utm.bridge.mavlink_source import _mavutil
from utm.bridge.publish import StatePublisher
from utm.loopback import free_port
from utm.transport import ZenohBus, build_config, open_session, wait_for_subscribers
from utm.transport.bus import InMemoryBus
from utm.wire import keys

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "mavlink.json"
UTM = str(Path(sys.executable).parent / "utm")
T0_US = 1_790_000_000_000_000


def write_tlog(path: Path, n_messages: int, n_vehicles: int) -> int:
    """A tlog of ``n_vehicles`` at 10 Hz; returns the number of messages written."""
    encs = [mav2.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(n_vehicles)]
    out = bytearray()
    count = 0

    def put(t_us: int, enc: Any, msg: Any) -> None:
        nonlocal count
        out.extend(t_us.to_bytes(8, "big") + bytes(msg.pack(enc)))
        enc.seq = (enc.seq + 1) % 256  # as MAVLink.send numbers frames (pack alone does not)
        count += 1

    for enc in encs:
        put(T0_US, enc, mav2.MAVLink_system_time_message(T0_US, 1000))
    tick = 0
    while count < n_messages:
        t = T0_US + 100_000 * tick
        for i, enc in enumerate(encs):
            lat = 473_977_000 + 100 * i + tick
            put(t, enc, mav2.MAVLink_gps_raw_int_message(
                t, 3, lat, 85_456_000, 500_000, 100, 100, 50, 0, 12,
                alt_ellipsoid=548_000, h_acc=800, v_acc=1500, vel_acc=200))  # fmt: skip
            put(t, enc, mav2.MAVLink_global_position_int_message(
                1000 + 100 * tick, lat, 85_456_000, 500_100, 20_000, 150, -250, -30, 9000))  # fmt: skip
        tick += 1
    path.write_bytes(bytes(out))
    return count


def _timed(fn: Any) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def decode_rates(path: Path, n: int, repeat: int) -> dict[str, Any]:
    mavutil = _mavutil()

    def baseline() -> None:
        conn = mavutil.mavlogfile(str(path), robust_parsing=True)
        while conn.recv_msg() is not None:
            pass
        conn.close()

    published: list[int] = []

    def bridge_memory() -> None:
        source = open_source(str(path))
        with StatePublisher(InMemoryBus(), airspace="bench", operator_id="op-1") as pub:
            run_bridge(source, pub, threading.Event())
        source.close()
        published.append(pub.published)

    def bridge_zenoh() -> None:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        got = [0]
        with open_session(build_config(listen=[endpoint])) as a, open_session(build_config(connect=[endpoint])) as b:
            sub = b.declare_subscriber("utm/v2/bench/**", lambda _s: got.__setitem__(0, got[0] + 1))
            bus = ZenohBus(a)
            probe = bus.publisher(keys.state_key("bench", "op-1", "mav-1"))
            wait_for_subscribers(probe, 10.0)
            probe.close()
            source = open_source(str(path))
            t0 = time.perf_counter()
            with StatePublisher(bus, airspace="bench", operator_id="op-1") as pub:
                run_bridge(source, pub, threading.Event())
            elapsed = time.perf_counter() - t0
            source.close()
            deadline = time.monotonic() + 30
            while got[0] < pub.published and time.monotonic() < deadline:
                time.sleep(0.01)
            sub.undeclare()
        zenoh_runs.append((elapsed, got[0], pub.published))

    zenoh_runs: list[tuple[float, int, int]] = []
    base_runs, mem_runs = [], []
    for _ in range(repeat):  # interleaved, best of each: the machine is shared and its load moves
        base_runs.append(_timed(baseline))
        mem_runs.append(_timed(bridge_memory))
        bridge_zenoh()
    base, mem = min(base_runs), min(mem_runs)
    z_elapsed = min(r[0] for r in zenoh_runs)
    states = published[0]
    return {
        "messages": n,
        "states": states,
        "baseline_pymavlink_reader_messages_per_s": round(n / base),
        "bridge_in_memory_messages_per_s": round(n / mem),
        "bridge_in_memory_states_per_s": round(states / mem),
        "bridge_zenoh_messages_per_s": round(n / z_elapsed),
        "bridge_zenoh_states_received": min(r[1] for r in zenoh_runs),
        "bridge_share_of_time_pct": round(100 * (mem - base) / mem, 1),
    }


def _utm_position(enc: Any, t_us: int) -> bytes:
    return bytes(mav2.MAVLink_utm_global_position_message(
        t_us, b"UAS-1".ljust(18, b"\0"), 473_978_000, 85_457_000, 560_000, 30_000, -100, 400, 50,
        1200, 2500, 300, 0, 0, 0, 100, 3, 1 | 2 | 4 | 8 | 16 | 32 | 64).pack(enc))  # fmt: skip


def latency(seconds: float, rate: float) -> dict[str, Any]:
    enc = mav2.MAVLink(None, srcSystem=9, srcComponent=1)
    period = 1.0 / rate
    # baseline: the same datagrams into a socket of this process
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    floor: list[float] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for _ in range(int(seconds * rate)):
            t_ns = time.time_ns()
            tx.sendto(_utm_position(enc, t_ns // 1000), rx.getsockname())
            rx.recv(65536)
            floor.append((time.time_ns() - t_ns) / 1e6)
            time.sleep(period)
    rx.close()

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    udp_port = free_port(socket.SOCK_DGRAM)
    lat: list[float] = []
    with open_session(build_config(listen=[endpoint])) as session:
        bus = ZenohBus(session)
        recv: list[tuple[int, bytes]] = []
        sub = session.declare_subscriber(
            "utm/v2/bench-lat/**", lambda s: recv.append((time.time_ns(), s.payload.to_bytes()))
        )
        cmd = [UTM, "bridge", "mavlink", f"udpin:127.0.0.1:{udp_port}", "--operator", "op-1"]
        cmd += ["--airspace", "bench-lat", "--connect", endpoint, "--dev", "--for", str(seconds + 60)]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
                deadline = time.monotonic() + 30
                while not recv and time.monotonic() < deadline:  # warm up: the bridge process is up
                    tx.sendto(_utm_position(enc, time.time_ns() // 1000), ("127.0.0.1", udp_port))
                    time.sleep(0.1)
                time.sleep(0.5)
                recv.clear()
                for _ in range(int(seconds * rate)):
                    tx.sendto(_utm_position(enc, time.time_ns() // 1000), ("127.0.0.1", udp_port))
                    time.sleep(period)
                time.sleep(0.5)
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        sub.undeclare()
        del bus
    from utm.wire import decode_state

    for t_recv, payload in recv:
        lat.append((t_recv - decode_state(payload).send_time_ns) / 1e6)
    return {
        "rate_hz": rate,
        "seconds": seconds,
        "baseline_udp_loopback_one_way": latency_percentiles_ms(floor),
        "bridge_process_source_stamp_to_zenoh_subscriber": latency_percentiles_ms(lat),
        "stamp": "UTM_GLOBAL_POSITION.time (UTC µs, TIME_VALID), set by the sender just before sendto",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=40_000)
    parser.add_argument("--vehicles", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=50.0)
    args = parser.parse_args()
    load = list(os.getloadavg())
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tlog"
        n = write_tlog(path, args.messages, args.vehicles)
        rates = decode_rates(path, n, args.repeat)
    print(rates)
    lat = latency(args.seconds, args.rate)
    print(lat)
    write_results(
        RESULTS,
        {
            "benchmark": "mavlink",
            "command": " ".join(["bench/bench_mavlink.py", *sys.argv[1:]]),
            "vehicles": args.vehicles,
            "decode": rates,
            "latency": lat,
            "machine": machine(load),
        },
    )


if __name__ == "__main__":
    main()
