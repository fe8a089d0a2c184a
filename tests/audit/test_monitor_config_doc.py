"""A recorded monitor configuration replays as it was judged."""

from __future__ import annotations

import dataclasses
import json

from utm.audit.monitor_tap import monitor_config_from
from utm.monitor.config import MonitorConfig


def test_recording_without_threshold_replays_with_the_fixed_radius() -> None:
    doc = json.loads(json.dumps(dataclasses.asdict(MonitorConfig())))
    doc.pop("threshold")
    assert monitor_config_from(doc).threshold == "fixed"


def test_recorded_threshold_is_kept() -> None:
    doc = json.loads(json.dumps(dataclasses.asdict(MonitorConfig(threshold="held_age", age_margin_s=0.1))))
    cfg = monitor_config_from(doc)
    assert (cfg.threshold, cfg.age_margin_s) == ("held_age", 0.1)
