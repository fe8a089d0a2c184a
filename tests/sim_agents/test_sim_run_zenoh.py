"""``utm sim run`` in its own process on loopback, received here with plain Zenoh (no utm.transport).

Every payload is validated against the JSON Schema files in ``schemas/`` (the files, not the Python
types); two runs with the same seed and epoch give byte-identical streams; in real time the measured
delay is the injected ``tau_d``; Ctrl-C ends a run cleanly.
"""

from __future__ import annotations

import dataclasses as dc
import json
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import zenoh

from sim_agents.engine import Engine
from sim_agents.scenario import load_scenario
from tests.transport.loopback import free_port

ROOT = Path(__file__).resolve().parents[2]
UTM = str(Path(sys.executable).parent / "utm")
EPOCH = 1_800_000_000_000_000_000

pytestmark = pytest.mark.integration


def _validator(name: str) -> jsonschema.Draft202012Validator:
    doc = json.loads((ROOT / "schemas" / name).read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(doc)
    return jsonschema.Draft202012Validator(doc)


def _fly(args: list[str], airspace: str, *, timeout: float = 60.0, interrupt_after: float | None = None):
    """Listen on a free loopback port, start ``utm sim run`` connecting to it, collect until it exits."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    received: list[tuple[str, bytes, int]] = []
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(f"utm/v2/{airspace}/**", zenoh.handlers.FifoChannel(200_000))
        cmd = [UTM, "sim", "run", *args, "--connect", endpoint, "--airspace", airspace]
        cmd += ["--no-register", "--wait-subscribers", "20", "--no-progress"]
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        try:
            deadline = time.monotonic() + timeout
            started = time.monotonic()
            sent_signal = False
            quiet_since = None
            while time.monotonic() < deadline:
                if (
                    interrupt_after is not None
                    and not sent_signal
                    and received
                    and time.monotonic() - started > interrupt_after
                ):
                    proc.send_signal(signal.SIGINT)  # our own child, by pid
                    sent_signal = True
                sample = sub.try_recv()
                if sample is not None:
                    received.append((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))
                    quiet_since = None
                    continue
                if proc.poll() is not None:
                    quiet_since = quiet_since or time.monotonic()
                    if time.monotonic() - quiet_since > 0.5:
                        break
                time.sleep(0.001)
            out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        sub.undeclare()
    return proc.returncode, out.decode(), err.decode(), received


def _expected_delivered(spec) -> int:
    return sum(len(o.delivered) for o in Engine(spec).stream() if o.k >= 0)


def test_every_payload_is_schema_valid_and_nothing_is_lost_on_the_way():
    state_schema = _validator("vehicle_state.schema.json")
    args = ["paper_one_obstacle", "--case", "C", "--duration", "3", "--fast", "--epoch-ns", str(EPOCH)]
    code, out, err, received = _fly(args, "sim-schema")
    assert code == 0, err
    states = truths = 0
    seqs: dict[str, list[int]] = defaultdict(list)
    for key, payload, _ in received:
        doc = json.loads(payload)
        state_schema.validate(doc)
        kind, operator, vid = key.split("/")[3:6]
        assert operator == "sim"  # the operator `utm sim run` registers under by default
        assert doc["vehicle_id"] == vid
        if kind == "state":
            states += 1
            seqs[vid].append(doc["seq"])
        else:
            assert kind == "truth"
            truths += 1
    spec = dc.replace(load_scenario("paper_one_obstacle", case="C"), duration=3.0)
    assert states == _expected_delivered(spec)
    assert truths == 2 * (spec.n_steps + 1)
    for vid, seq in seqs.items():
        assert seq == sorted(seq), vid  # simulated-time order per vehicle
    assert f"{states} states" in out


def test_batched_payloads_are_schema_valid():
    batch_schema = _validator("state_batch.schema.json")
    args = ["paper_three_obstacles", "--case", "B", "--duration", "2", "--fast", "--batch", "--no-truth"]
    code, _, err, received = _fly(args, "sim-batch")
    assert code == 0, err
    total = 0
    for key, payload, _ in received:
        doc = json.loads(payload)
        batch_schema.validate(doc)
        assert key.split("/")[3:5] == ["batch", doc["fleet"]]
        total += len(doc["states"])
    spec = dc.replace(load_scenario("paper_three_obstacles", case="B"), duration=2.0)
    assert total == _expected_delivered(spec)


def test_same_seed_same_epoch_gives_identical_streams():
    args = ["paper_one_obstacle", "--case", "B", "--duration", "2", "--fast", "--epoch-ns", str(EPOCH)]
    runs = []
    for _ in range(2):
        code, _, err, received = _fly(args, "sim-repeat")
        assert code == 0, err
        per_key: dict[str, list[bytes]] = defaultdict(list)
        for key, payload, _ in received:
            per_key[key].append(payload)
        runs.append(dict(per_key))
    assert runs[0] == runs[1]
    code, _, err, received = _fly([*args, "--seed", "99"], "sim-repeat")
    assert code == 0, err
    assert sorted(p for _, p, _ in received) != sorted(p for key in runs[0] for p in runs[0][key])


def test_realtime_delay_measured_at_the_receiver_is_tau_d():
    args = ["paper_one_obstacle", "--case", "B", "--duration", "2.5", "--realtime", "--no-truth"]
    code, _, err, received = _fly(args, "sim-delay")
    assert code == 0, err
    delays = np.array([(rx - json.loads(p)["send_time_ns"]) / 1e9 for _, p, rx in received])
    assert delays.size > 300
    # tau_d = 1 s is injected; what the transport and the pacing add on loopback stays small.
    assert 1.0 <= np.median(delays) < 1.05
    assert np.percentile(delays, 99) < 1.2


def test_ctrl_c_stops_cleanly():
    args = ["paper_cooperative", "--realtime", "--no-truth"]
    t0 = time.monotonic()
    code, out, err, received = _fly(args, "sim-sigint", timeout=40.0, interrupt_after=1.5)
    assert code == 0, err
    assert "interrupted" in out
    assert received and time.monotonic() - t0 < 30.0
