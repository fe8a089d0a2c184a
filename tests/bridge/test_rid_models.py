"""The msgspec twins of uas_standards' models agree with ``ImplicitDict.parse``, the library's own parser."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import hypothesis.strategies as st
import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from implicitdict import ImplicitDict
from uas_standards.astm.f3411.v22a import api as f3411

from utm.bridge.rid import FLAVOURS, MODELS, RidDrop, decode_state
from utm.bridge.rid_models import twin
from utm.wire import VehicleState

ZURICH = Path(__file__).parent / "data" / "interuss" / "zurich.json"
STATES = [s for f in json.loads(ZURICH.read_text())["flights"] for s in f["states"]]


def _as_f3411(state: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(state)
    out["timestamp"] = {"value": state["timestamp"], "format": "RFC3339"}
    return out


def test_twins_mirror_the_library_fields_and_defaults() -> None:
    tw = twin(f3411.RIDAircraftState)
    assert set(tw.__struct_fields__) == set(f3411.RIDAircraftState.__annotations__)
    s = msgspec.convert(
        _as_f3411({"timestamp": "2022-01-01T00:00:01Z", "position": {}}) | {"speed_accuracy": "SA1mps"}, tw
    )
    assert (s.track, s.speed, s.vertical_speed, s.position.alt) == (361, 255, 63, -1000)  # F3411's "unknown"s
    assert s.speed_accuracy is f3411.SpeedAccuracy.SA1mps
    with pytest.raises(msgspec.ValidationError):  # speed_accuracy is required in F3411-22a
        msgspec.convert({"timestamp": {"value": "2022-01-01T00:00:01Z"}, "position": {}}, tw)


@pytest.mark.parametrize("flavour", ["injection", "f3411"])
def test_real_states_decode_alike(flavour: str) -> None:
    for raw in STATES:
        doc = raw if flavour == "injection" else _as_f3411(raw)
        mine = msgspec.convert(doc, MODELS[flavour], strict=True)  # type: ignore[index]
        lib = ImplicitDict.parse(doc, FLAVOURS[flavour])  # type: ignore[index]
        assert mine.track == lib.track and mine.speed == lib.speed and mine.vertical_speed == lib.vertical_speed
        assert (mine.position.lat, mine.position.lng, mine.position.alt) == (
            lib.position.lat,
            lib.position.lng,
            lib.position.alt,
        )
        assert mine.position.accuracy_h is lib.position.accuracy_h and mine.speed_accuracy is lib.speed_accuracy


_json = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers(-(10**6), 10**6) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=10), inner, max_size=3),
    max_leaves=8,
)
_FIELDS = ["timestamp", "track", "speed", "vertical_speed", "speed_accuracy", "operational_status", "position",
           "position.lat", "position.lng", "position.alt", "position.accuracy_h", "position.extrapolated",
           "position.height", "timestamp_accuracy"]  # fmt: skip
_ENUMS = ["SA1mps", "SA10mpsPlus", "HA3m", "Airborne", "Ground", "TakeoffLocation", "W84"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    k=st.integers(0, len(STATES) - 1),
    field=st.sampled_from(_FIELDS),
    value=_json | st.sampled_from(_ENUMS) | st.floats(-400, 400),
)
def test_what_a_twin_accepts_the_library_accepts_with_the_same_values(k: int, field: str, value: object) -> None:
    raw = copy.deepcopy(STATES[k])
    head, _, tail = field.partition(".")
    (raw[head] if tail else raw)[tail or head] = value
    if isinstance(out := decode_state(raw, "injection", "rid-x"), RidDrop) and out.reason == "schema":
        return  # the twin is stricter on JSON types (true or "5" are not numbers); nothing more to compare
    mine = msgspec.convert(raw, MODELS["injection"], strict=True)
    lib = ImplicitDict.parse(raw, FLAVOURS["injection"])  # must not raise: it is the reference
    if isinstance(out, VehicleState):
        assert abs(out.send_time_ns - lib.timestamp.datetime.timestamp() * 1e9) < 1e3  # float s: ~0.2 us
    for name in ("track", "speed", "vertical_speed", "timestamp_accuracy"):
        assert getattr(mine, name) == lib.get(name)
    assert (mine.speed_accuracy, mine.operational_status) == (lib.get("speed_accuracy"), lib.get("operational_status"))
    assert (mine.timestamp is None) == (lib.get("timestamp") is None)
    if mine.position is not None:
        for name in ("lat", "lng", "alt", "accuracy_h", "accuracy_v", "extrapolated"):
            assert getattr(mine.position, name) == lib.position.get(name), name
