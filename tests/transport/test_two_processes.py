"""Two separate processes on loopback: a publisher process with a real Zenoh peer session, and this test
subscribing with plain Zenoh and validating every payload against the JSON Schema files in ``schemas/``
(the files, not the Python types)."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import jsonschema
import pytest
import zenoh

from tests.transport.loopback import free_port

ROOT = Path(__file__).resolve().parents[2]
VEHICLES, TICKS = 5, 60


def _validator(name: str) -> jsonschema.Draft202012Validator:
    doc = json.loads((ROOT / "schemas" / name).read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator.check_schema(doc)
    return jsonschema.Draft202012Validator(doc)


@pytest.mark.integration
def test_every_payload_from_another_process_is_schema_valid() -> None:
    state_schema = _validator("vehicle_state.schema.json")
    batch_schema = _validator("state_batch.schema.json")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    airspace = "two-proc"
    received: list[tuple[str, bytes]] = []

    args = ["--listen", endpoint, "--airspace", airspace, "--vehicles", str(VEHICLES), "--ticks", str(TICKS)]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.transport.publisher_proc", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        # Plain zenoh on purpose: nothing from utm.transport on the receiving side.
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("connect/timeout_ms", "10000")
        with zenoh.open(conf) as session:
            sub = session.declare_subscriber(f"utm/v2/{airspace}/**", zenoh.handlers.FifoChannel(10_000))
            expected = VEHICLES * TICKS + TICKS
            deadline = time.monotonic() + 30.0
            while len(received) < expected and time.monotonic() < deadline:
                sample = sub.try_recv()
                if sample is None:
                    if proc.poll() is not None and proc.returncode != 0:
                        break
                    time.sleep(0.005)
                    continue
                received.append((str(sample.key_expr), sample.payload.to_bytes()))
            sub.undeclare()
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()  # our own child, by pid
            proc.wait(timeout=10)
    assert proc.returncode == 0, err.decode()
    assert json.loads(out) == {"states": VEHICLES * TICKS, "batches": TICKS}

    seqs: dict[str, list[int]] = defaultdict(list)
    batches = 0
    for key, payload in received:
        doc = json.loads(payload)
        parts = key.split("/")
        if parts[3] == "state":
            state_schema.validate(doc)
            assert parts[4] == "op"
            assert doc["vehicle_id"] == parts[5]
            seqs[doc["vehicle_id"]].append(doc["seq"])
        else:
            assert parts[3] == "batch", key
            batch_schema.validate(doc)
            assert len(doc["states"]) == VEHICLES
            batches += 1
    # BLOCK congestion control on loopback: nothing lost, per-key order kept.
    assert batches == TICKS
    assert sorted(seqs) == [f"uav-{i}" for i in range(VEHICLES)]
    assert all(s == list(range(TICKS)) for s in seqs.values())
