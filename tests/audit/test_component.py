"""The recorder as a component of the embedded service: starts and finishes with the app, truth over real Zenoh."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from mcap.reader import make_reader

from tests.transport.loopback import free_port
from utm.api import create_app
from utm.audit.component import audit_component
from utm.audit.settings import AuditSettings
from utm.registry.db import create_engine_for, upgrade_to_head
from utm.settings import Settings
from utm.transport import Delivery, ZenohBus, build_config, open_session, wait_for_subscribers
from utm.wire import VehicleState, encode, keys


@pytest.mark.integration
def test_component_records_truth_and_monitor_metadata(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    settings = Settings(data_dir=tmp_path, database_url=None, zenoh_listen=[endpoint], airspace="svc")
    engine = create_engine_for(settings.resolved_database_url())
    upgrade_to_head(engine)
    engine.dispose()
    asettings = AuditSettings(out_dir=tmp_path / "rec", flush_interval_s=0.1)
    app = create_app(settings, components=[audit_component(settings, asettings)])
    with TestClient(app) as client:
        tap = app.state.audit_tap
        assert tap is not None and tap.recorder is not None
        with open_session(build_config(mode="peer", connect=[endpoint])) as session:
            pub = ZenohBus(session).publisher(keys.truth_key("svc", "op", "v1"), Delivery.MONITORED)
            assert wait_for_subscribers(pub, 10.0)
            for k in range(20):
                pub.put(encode(VehicleState("v1", k, time.time_ns(), 47.0, 8.0, 400.0, 0.0, 0.0, 0.0)))
            deadline = time.monotonic() + 5
            while tap.recorder.stats().written < 20 and time.monotonic() < deadline:
                time.sleep(0.02)
            pub.close()
        health = client.get("/healthz")
        assert health.status_code == 200 and health.json()["checks"]["audit"] is True
    [path] = list((tmp_path / "rec").glob("*.mcap"))
    with open(path, "rb") as f:
        reader = make_reader(f)
        truth = [m for _, c, m in reader.iter_messages() if c.topic == keys.truth_key("svc", "op", "v1")]
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert [json.loads(m.data)["seq"] for m in truth] == list(range(20))
    assert json.loads(meta["utm.monitor"]["service_config"])["airspace"] == "svc"
    assert "utm.recording_end" in meta  # finished cleanly with the app


def test_feed_subscribes_to_the_tiled_inputs_too() -> None:
    """``utm record`` hears a tiled deployment (``utm/v3``); a feed of truth alone (``utm serve``) does not."""
    from utm.audit.feed import ZenohFeed

    sink = None  # never called: nothing is declared before start()
    assert ZenohFeed(None, "zrh", sink).key_exprs == ["utm/v2/zrh/**", "utm/v3/zrh/**"]  # type: ignore[arg-type]
    assert ZenohFeed(None, "zrh", sink, kinds=("truth",)).key_exprs == ["utm/v2/zrh/truth/**"]  # type: ignore[arg-type]
    both = ZenohFeed(None, "zrh", sink, kinds=("state", "alerts")).key_exprs  # type: ignore[arg-type]
    assert both == ["utm/v2/zrh/state/**", "utm/v2/zrh/alerts/**", "utm/v3/zrh/state/**"]
