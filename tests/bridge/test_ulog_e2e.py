"""``utm bridge ulog`` in its own process on a real PX4 log: Zenoh out, schema-checked here, Ctrl-C mid-replay.

This process listens on Zenoh (plain ``zenoh``, no utm.transport) and
validates every payload against ``schemas/state_batch.schema.json`` (the
file, not the Python type).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import pytest
import zenoh

from tests.bridge.processes import interrupt, listening_peer, running, schema_validator
from tests.transport.loopback import free_port
from utm.wire import keys
from utm.wire.tiles import tile_of

UTM = str(Path(sys.executable).parent / "utm")
LOG = Path(__file__).parent / "data" / "ulog" / "sample_px4_events.ulg"

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("tiled", [False, True], ids=["v2", "tiled-v3"])
def test_ulog_replay_reaches_a_zenoh_subscriber_as_valid_batches_and_stops_on_sigint(tiled: bool) -> None:
    validator = schema_validator("state_batch.schema.json")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(listening_peer(endpoint)) as session:
        version = "v3" if tiled else "v2"
        sub = session.declare_subscriber(f"utm/{version}/ulog-e2e/**", zenoh.handlers.FifoChannel(10_000))
        cmd = [UTM, "bridge", "ulog", str(LOG), "--operator", "op-u", "--airspace", "ulog-e2e", "--fleet", "px4"]
        cmd += ["--vehicle", "drone-u", "--speed", "1", "--retime", "--connect", endpoint, "--dev"]
        cmd += ["--wait-subscribers", "15", "--no-progress", *(["--tiled"] if tiled else [])]
        states: list[dict] = []
        with running(cmd) as proc:
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and len(states) < 5:  # the 21 s log at 1x: stop it early
                sample = sub.try_recv()
                if sample is None:
                    time.sleep(0.01)
                    continue
                doc = json.loads(sample.payload.to_bytes())
                validator.validate(doc)
                if tiled:  # the batch of the states' own tile
                    tiles = {tile_of(s["lat"], s["lon"]) for s in doc["states"]}
                    assert len(tiles) == 1
                    tile = tiles.pop()
                    assert str(sample.key_expr) == keys.batch_key_v3("ulog-e2e", "op-u", tile, "px4")
                else:
                    assert str(sample.key_expr) == "utm/v2/ulog-e2e/batch/op-u/px4"
                states.extend(doc["states"])
            text = interrupt(proc)
            while (sample := sub.try_recv()) is not None:  # what it put before it stopped
                states.extend(json.loads(sample.payload.to_bytes())["states"])
        sub.undeclare()
    assert proc.returncode == 0, text
    assert 5 <= len(states) < 109, text  # stopped mid-replay
    assert f"published {len(states)} states of 1 vehicles" in text, text  # nothing published was lost
    assert [s["seq"] for s in states] == list(range(len(states)))
    assert {s["vehicle_id"] for s in states} == {"drone-u"}
    # --retime: the first state was sent about now, not on 2024-03-18
    assert abs(states[0]["send_time_ns"] - time.time_ns()) < 120e9
