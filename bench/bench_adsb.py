"""Benchmark: the ADS-B bridge's decode rate and its source-stamp -> published latency, on real frames.

Input: the real flight of ``traffic``'s samples (``rs1090/full_flight_short.jsonl``, 57,793 time-stamped
Mode S frames of one A320, CDG to Toulouse; read from the installed package).

- Decode rate, runs interleaved, best of ``--repeat`` (the machine is shared).  Baseline in the same
  run: pyModeS's ``PipeDecoder.decode`` alone on every frame (the decoder the bridge is built on).
  Then the bridge into the in-memory bus (framing of the time-stamped AVR line, pyModeS, the state,
  the checks, wire validation, encoding), on every frame (the bridge reads the DF with pyModeS first and
  decodes only DF 17/18 fully: 73 % of this feed is Comm-B/ACAS/altitude replies), and on the ADS-B
  frames only against pyModeS on the same frames.  Beast framing alone: the flight's frames as a Beast stream,
  :class:`~utm.bridge.adsb_sources.BeastFramer` against pyModeS's own (private) Beast parser.
- Latency: ``utm bridge adsb --source HOST:PORT`` in its own process; this process serves a TCP port
  with ``--seconds`` of the flight's frames at their recorded pace, each line stamped with the wall
  time just before it is sent (``<unix time> *<hex>;``: the source time stamp), and receives the states
  on Zenoh: receive time minus ``send_time_ns``.  Baseline in the same run: the same lines through a
  TCP connection into this process (the loopback floor).

    .venv/bin/python bench/bench_adsb.py [--repeat 3] [--seconds 40]

Writes bench/results/adsb.json.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import pyModeS
import zenoh
from _common import latency_percentiles_ms, machine, write_results  # bench/ is on sys.path when a script runs

from utm.bridge.adsb import AdsbBridge
from utm.bridge.adsb_sources import BeastFramer
from utm.bridge.publish import StatePublisher
from utm.bridge.samples import FULL_FLIGHT, traffic_sample
from utm.loopback import free_port
from utm.transport import build_config, open_session
from utm.transport.bus import InMemoryBus
from utm.wire import decode_state

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "adsb.json"
UTM = str(Path(sys.executable).parent / "utm")


def _rows() -> list[dict[str, Any]]:
    with traffic_sample(FULL_FLIGHT).open("rb") as f:
        return [msgspec.json.decode(line) for line in f]


def _beast(frames: list[tuple[float, str]]) -> bytes:
    out = bytearray()
    for i, (_t, hexstr) in enumerate(frames):
        raw = bytes.fromhex(hexstr)
        body = (i * 1000).to_bytes(6, "big") + b"\x40" + raw
        out += b"\x1a" + (b"\x33" if len(raw) == 14 else b"\x32") + body.replace(b"\x1a", b"\x1a\x1a")
    return bytes(out)


def decode_rates(rows: list[dict[str, Any]], repeat: int) -> dict[str, Any]:
    frames = [(float(r["timestamp"]), str(r["frame"]).upper()) for r in rows]
    lines = [f"{t!r} *{h};" for t, h in frames]
    adsb_lines = [line for line, r in zip(lines, rows, strict=True) if r["df"] == "17"]
    beast = _beast(frames)

    adsb_frames = [f for f, r in zip(frames, rows, strict=True) if r["df"] == "17"]

    def baseline(which: list[tuple[float, str]]) -> int:
        dec = pyModeS.PipeDecoder(pair_window=10.0)
        for t, h in which:
            dec.decode(h, timestamp=t)
        return 0

    def bridge(which: list[str]) -> int:
        pub = StatePublisher(InMemoryBus(), airspace="bench", operator_id="adsb")
        b = AdsbBridge(pub, clock=lambda: 0.0)
        for line in which:
            b.feed_line(line)
        return pub.published

    def framer() -> int:
        return sum(1 for _ in BeastFramer().feed(beast))

    def pymodes_beast() -> int:
        from pyModeS.cli._source import _parse_beast_buffer

        return len(_parse_beast_buffer(beast)[0])

    names = ("baseline", "baseline_adsb", "all", "adsb", "framer", "pymodes_beast")
    runs: dict[str, list[float]] = {k: [] for k in names}
    states: dict[str, int] = {}
    for _ in range(repeat):
        for name, fn in (
            ("baseline", lambda: baseline(frames)),
            ("baseline_adsb", lambda: baseline(adsb_frames)),
            ("all", lambda: bridge(lines)),
            ("adsb", lambda: bridge(adsb_lines)),
            ("framer", framer),
            ("pymodes_beast", pymodes_beast),
        ):
            t0 = time.perf_counter()
            states[name] = fn()
            runs[name].append(time.perf_counter() - t0)
    best = {k: min(v) for k, v in runs.items()}
    return {
        "frames": len(frames),
        "adsb_frames": len(adsb_lines),
        "states": states["all"],
        "baseline_pymodes_pipedecoder_messages_per_s": round(len(frames) / best["baseline"]),
        "bridge_in_memory_messages_per_s": round(len(frames) / best["all"]),
        "bridge_in_memory_states_per_s": round(states["all"] / best["all"]),
        "baseline_pymodes_pipedecoder_adsb_only_messages_per_s": round(len(adsb_frames) / best["baseline_adsb"]),
        "bridge_in_memory_adsb_only_messages_per_s": round(len(adsb_lines) / best["adsb"]),
        "bridge_share_of_time_adsb_only_pct": round(100 * (best["adsb"] - best["baseline_adsb"]) / best["adsb"], 1),
        "beast_framer_frames_per_s": round(states["framer"] / best["framer"]),
        "baseline_pymodes_beast_parser_frames_per_s": round(states["pymodes_beast"] / best["pymodes_beast"]),
    }


def _paced(rows: list[dict[str, Any]], seconds: float) -> list[tuple[float, str]]:
    """(offset s, hex) of the frames received in ``seconds`` from the first airborne position on."""
    i0 = next(i for i, r in enumerate(rows) if r.get("bds") == "05" and "latitude" in r)
    t0 = rows[i0]["timestamp"]
    return [(r["timestamp"] - t0, str(r["frame"]).upper()) for r in rows[i0:] if r["timestamp"] - t0 < seconds]


def _serve(conn: socket.socket, frames: list[tuple[float, str]]) -> None:
    w0 = time.monotonic()
    for dt, hexstr in frames:
        delay = dt - (time.monotonic() - w0)
        if delay > 0:
            time.sleep(delay)
        conn.sendall(f"{time.time()!r} *{hexstr};\n".encode())


def latency(rows: list[dict[str, Any]], seconds: float) -> dict[str, Any]:
    frames = _paced(rows, seconds)
    # baseline: the same lines through a loopback TCP connection into this process
    floor: list[float] = []
    with socket.create_server(("127.0.0.1", 0)) as srv:
        tx = socket.create_connection(srv.getsockname())
        rx, _ = srv.accept()
        with tx, rx:
            for _dt, hexstr in frames[:2000]:
                t = time.time()
                tx.sendall(f"{t!r} *{hexstr};\n".encode())
                buf = b""
                while not buf.endswith(b"\n"):
                    buf += rx.recv(4096)
                floor.append((time.time() - float(buf.split(b" ", 1)[0])) * 1e3)

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    recv: list[tuple[int, bytes]] = []
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(60)
    with open_session(build_config(listen=[endpoint])) as session:
        sub = session.declare_subscriber(
            "utm/v2/bench-lat/**", lambda s: recv.append((time.time_ns(), s.payload.to_bytes()))
        )
        cmd = [UTM, "bridge", "adsb", "--source", f"127.0.0.1:{srv.getsockname()[1]}", "--airspace", "bench-lat"]
        cmd += ["--connect", endpoint, "--mode", "peer", "--dev"]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        summary = ""
        try:
            conn, _ = srv.accept()
            time.sleep(2.0)  # the bridge's Zenoh session finds this one
            with conn:
                server = threading.Thread(target=_serve, args=(conn, frames))
                server.start()
                server.join()
                time.sleep(1.0)
            proc.send_signal(signal.SIGINT)
            _, summary = proc.communicate(timeout=30)
        finally:
            srv.close()
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        sub.undeclare()
    lat = [(t_recv - decode_state(payload).send_time_ns) / 1e6 for t_recv, payload in recv]
    return {
        "seconds": seconds,
        "frames_sent": len(frames),
        "states_received": len(recv),
        "baseline_tcp_loopback_one_way": latency_percentiles_ms(floor),
        "bridge_process_source_stamp_to_zenoh_subscriber": latency_percentiles_ms(lat) if lat else None,
        "stamp": "time-stamped AVR line '<unix time> *hex;', the time set by the sender just before sendall",
        "bridge_summary": summary.strip().splitlines()[-4:],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=40.0)
    args = parser.parse_args()
    load = list(os.getloadavg())
    rows = _rows()
    rates = decode_rates(rows, args.repeat)
    print(rates)
    lat = latency(rows, args.seconds)
    print(lat)
    write_results(
        RESULTS,
        {
            "benchmark": "adsb",
            "command": " ".join(["bench/bench_adsb.py", *sys.argv[1:]]),
            "input": "traffic's rs1090/full_flight_short.jsonl (real frames, one A320)",
            "decode": rates,
            "latency": lat,
            "zenoh": zenoh.__version__ if hasattr(zenoh, "__version__") else None,
            "machine": machine(load),
        },
    )


if __name__ == "__main__":
    main()
