"""End to end: ``utm bridge adsb --dev`` in its own process replays a real recording onto a Zenoh
peer session on loopback; this process subscribes with plain Zenoh and validates every payload
against ``schemas/vehicle_state.schema.json`` (the file, not the Python type).

The recording is 40 s of the real CDG climb-out in ``traffic``'s samples (``tests/bridge/real_flight.py``),
written at test time in the recording's own JSON-lines format: nothing of it is committed."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import pytest
import zenoh

from tests.bridge import real_flight
from tests.transport.loopback import free_port

ROOT = Path(__file__).resolve().parents[2]
WINDOW_S = 40.0
SPEEDUP = 10.0
"""The live feed is paced at 10x its recorded time: dump1090's AVR port has no time stamps, so the
bridge stamps receive time, and an unpaced burst would (rightly) be refused as implausible jumps."""


def _beast(i: int, hexstr: str) -> bytes:
    """One Beast frame as dump1090's port 30005 sends it: 0x1a, type, 6-byte 12 MHz counter, signal, frame,
    every 0x1a inside doubled."""
    raw = bytes.fromhex(hexstr)
    body = (i * 120_000).to_bytes(6, "big") + b"\x80" + raw
    return b"\x1a" + (b"3" if len(raw) == 14 else b"2") + body.replace(b"\x1a", b"\x1a\x1a")


def _avr_server(frames: list[tuple[float, str]], *, beast: bool = False) -> tuple[int, threading.Thread]:
    """A dump1090-like AVR (or Beast) port on 127.0.0.1: sends the frames to the first client, paced, then closes."""
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(30.0)
    port = int(srv.getsockname()[1])

    def serve() -> None:
        with srv:
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                return
            with conn:
                t0, w0 = frames[0][0], time.monotonic()
                for i, (t, hexstr) in enumerate(frames):
                    delay = (t - t0) / SPEEDUP - (time.monotonic() - w0)
                    if delay > 0:
                        time.sleep(delay)
                    line = _beast(i, hexstr) if beast else f"*{hexstr};\n".encode()
                    conn.sendall(line[:9])  # segments split mid-line, as TCP may
                    conn.sendall(line[9:])

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    return port, th


@pytest.mark.integration
@pytest.mark.parametrize(
    ("live", "fleet"),
    [(None, "rx-1"), ("avr", None), ("beast", None)],
    ids=["recording-batches", "live-avr-tcp", "live-beast-tcp"],
)
def test_bridge_publishes_onto_zenoh_and_every_state_is_schema_valid(
    live: str | None, fleet: str | None, tmp_path: Path
) -> None:
    def validator_for(name: str) -> jsonschema.Draft202012Validator:
        return jsonschema.Draft202012Validator(json.loads((ROOT / "schemas" / name).read_text(encoding="utf-8")))

    validator = validator_for("vehicle_state.schema.json")
    batch_validator = validator_for("state_batch.schema.json")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    airspace = "adsb-e2e"
    frames = real_flight.window(WINDOW_S)
    if live:  # dump1090's AVR port carries no time stamps: the bridge stamps receive time
        port, _ = _avr_server([(r["timestamp"], r["frame"].upper()) for r in frames], beast=live == "beast")
        src = ["--source", f"127.0.0.1:{port}", "--format", live]
    else:
        recording = tmp_path / "climb_out.jsonl"
        recording.write_text("\n".join(real_flight.json_lines(frames)) + "\n", encoding="utf-8")
        src = ["--recording", str(recording)]
    if fleet is not None:
        src += ["--fleet", fleet]
    cmd = [
        sys.executable, "-m", "utm", "bridge", "adsb", *src, "--dev", "--mode", "peer",
        "--listen", endpoint, "--airspace", airspace, "--operator", "adsb-rx", "--wait-subscribers", "15",
        "--no-progress",
    ]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    received: list[tuple[str, bytes]] = []
    try:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("connect/timeout_ms", "15000")
        with zenoh.open(conf) as session:
            sub = session.declare_subscriber(f"utm/v2/{airspace}/**", zenoh.handlers.FifoChannel(10_000))
            deadline = time.monotonic() + 40.0
            while time.monotonic() < deadline:
                sample = sub.try_recv()
                if sample is None:
                    if proc.poll() is not None:
                        time.sleep(0.3)  # let the last samples arrive
                        while (s := sub.try_recv()) is not None:
                            received.append((str(s.key_expr), s.payload.to_bytes()))
                        break
                    time.sleep(0.005)
                    continue
                received.append((str(sample.key_expr), sample.payload.to_bytes()))
            sub.undeclare()
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()  # our own child, by pid
            proc.wait(timeout=10)
    assert proc.returncode == 0, err.decode()
    summary = err.decode()
    assert "published" in summary and "no_position" in summary
    published = int(summary.split("published ", 1)[1].split(" ", 1)[0])
    assert published >= 20
    states = []
    for key, payload in received:
        doc = json.loads(payload)
        if fleet is None:
            validator.validate(doc)
            assert key == f"utm/v2/{airspace}/state/adsb-rx/{doc['vehicle_id']}"
            states.append(doc)
        else:
            batch_validator.validate(doc)
            assert key == f"utm/v2/{airspace}/batch/adsb-rx/{fleet}"
            assert doc["fleet"] == fleet
            states.extend(doc["states"])
    assert len(states) == published
    for state in states:
        validator.validate(state)
        assert state["vehicle_id"] == "icao-393322"
    assert [s["seq"] for s in states] == list(range(published))
    if fleet is not None:
        assert 1 <= len(received) < published
