"""``utm bridge adsb --registry URL`` in its own process on a real recorded flight: the aircraft is registered
provisionally and its link, measured at the bridge, is in the registry marked as what it is."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.bridge import real_flight
from tests.registry.data import T0
from tests.transport.loopback import free_port
from utm.registry import links, operators
from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head
from utm.registry.models import Vehicle

ROOT = Path(__file__).resolve().parents[2]


def test_the_bridge_registers_the_aircraft_and_records_its_measured_link(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'registry.sqlite3'}"
    engine = create_engine_for(url)
    upgrade_to_head(engine)
    with unit_of_work(session_factory(engine)) as s:
        operators.create_operator(s, id="adsb-rx", name="ADS-B receiver", now=T0)
    recording = tmp_path / "climb_out.jsonl"
    recording.write_text("\n".join(real_flight.json_lines(real_flight.window(40.0))) + "\n", encoding="utf-8")
    cmd = [
        sys.executable, "-m", "utm", "bridge", "adsb", "--recording", str(recording), "--registry", url,
        "--dev", "--mode", "peer", "--listen", f"tcp/127.0.0.1:{free_port()}", "--airspace", "linkstats-e2e",
        "--operator", "adsb-rx", "--no-progress",
    ]  # fmt: skip
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr.decode()
    vid = f"icao-{real_flight.ICAO}"
    try:
        with session_factory(engine)() as s:
            v = s.get(Vehicle, vid)
            assert v is not None and v.provisional and v.kind == "obstacle"
            rows, total = links.list_links(s, vehicle_id=vid, origin="measured")
            assert total >= 1
            last = rows[0]
            # ADS-B: time stamps are the receiver's, nothing is numbered: no delay or loss is claimed
            assert (last.measured_by, last.delay_basis, last.loss_basis) == ("bridge", "receive_time", None)
            assert (last.delay_p50, last.loss_rate) == (None, None)
            # airborne positions come at about 2 Hz; the bridge publishes those it can decode completely
            assert last.samples is not None and last.samples >= 20
            assert last.interval_mean is not None and 0.3 < last.interval_mean < 3.0
            assert last.source == "utm bridge adsb (adsb-rx)"
    finally:
        engine.dispose()
