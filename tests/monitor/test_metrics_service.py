"""The service's one ``/metrics`` (prometheus-client): monitor, audit recorder and process, scraped over HTTP."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from tests.monitor.test_paper_zenoh import free_port, seed_admin
from tests.scrape import sample, types
from utm.api import create_app
from utm.audit.component import audit_component
from utm.audit.settings import AuditSettings
from utm.monitor.api import monitor_component
from utm.monitor.settings import MonitorSettings
from utm.settings import Settings
from utm.transport import Delivery, ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import VehicleState, encode, keys


@pytest.mark.integration
def test_one_scrape_shows_monitor_recorder_and_process(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = Settings(data_dir=tmp_path, database_url=None, zenoh_listen=[endpoint], airspace="met")
    auth = {"Authorization": f"Bearer {seed_admin(settings)}"}
    origin = (settings.airspace_lat0, settings.airspace_lon0, settings.airspace_alt0 + 50.0)
    asettings = AuditSettings(out_dir=tmp_path / "rec", flush_interval_s=0.1, record_truth=False)
    msettings = MonitorSettings(period_s=0.05, reload_s=0.5)
    components = [audit_component(settings, asettings), monitor_component(settings, msettings)]
    app = create_app(settings, components=components)
    with TestClient(app) as client, open_session(build_config(mode="peer", connect=[endpoint])) as session:
        pub = ZenohBus(session).publisher(keys.state_key("met", "op", "stranger"), Delivery.MONITORED)
        assert wait_for_subscribers(pub, 10.0)
        for k in range(5):  # a vehicle the registry does not know: counted, recorded
            pub.put(encode(VehicleState("stranger", k, time.time_ns(), *origin, 0.0, 0.0, 0.0)))
        pub.put(b"{not json")
        deadline = time.monotonic() + 20
        while True:
            text = client.get("/metrics", headers=auth).text
            seen = (
                sample(text, "utm_monitor_rejections_total", kind="malformed"),
                sample(text, "utm_audit_written_total"),
            )
            if (seen[0] == 1 and (seen[1] or 0) >= 6) or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        pub.close()
    assert seen[0] == 1, text
    assert (seen[1] or 0) >= 6, text  # 6 broadcasts, plus clock reads and registry loads
    assert sample(text, "utm_monitor_rejections_total", kind="unknown_vehicle") == 5, text
    kinds = types(text)
    assert kinds["utm_monitor_rejections"] == "counter" and kinds["utm_monitor_cycle_seconds"] == "histogram"
    assert kinds["utm_audit_queued"] == "gauge"
    assert (sample(text, "process_resident_memory_bytes") or 0) > 0
    assert sample(text, "utm_audit_failed") == 0
