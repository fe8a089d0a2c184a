"""F3411 Remote ID bridge on InterUSS's own test data (``tests/bridge/data/interuss``, Apache-2.0)."""

from __future__ import annotations

import copy
import datetime as dt
import itertools
import json
import math
import threading
from pathlib import Path
from typing import Any

import hypothesis.strategies as st
import numpy as np
import pymap3d
import pytest
from hypothesis import HealthCheck, given, settings

from utm.bridge.publish import StatePublisher
from utm.bridge.rid import RidDecoder, RidDrop, decode_state
from utm.bridge.rid_source import read_recording, run_bridge, states_of_flights_response
from utm.transport import InMemoryBus
from utm.wire import VehicleState, keys
from utm.wire import decode_state as wire_decode

DATA = Path(__file__).parent / "data" / "interuss"
ZURICH = DATA / "zurich.json"
AIR, OP = "zrh", "rid-op"
U_TURN, CIRCLE = "rid-d22a1cef-a3e0-437f-92b5-44c1453f4068", "rid-b238e812-7282-49c4-8567-f15da4815430"


def _bridge(path: Path, **kw: Any) -> tuple[StatePublisher, dict[str, list[VehicleState]]]:
    bus = InMemoryBus()
    got: dict[str, list[VehicleState]] = {}
    sub = bus.subscribe(keys.states_all(AIR))
    pub = StatePublisher(bus, airspace=AIR, operator_id=OP)
    run_bridge(read_recording(path), pub, threading.Event(), **kw)
    pub.close()
    for sample in sub.drain(10_000):
        s = wire_decode(sample.payload)
        got.setdefault(s.vehicle_id, []).append(s)
    sub.close()
    return pub, got


def _record() -> dict[str, Any]:
    return json.loads(ZURICH.read_text())


def _ns(ts: str) -> int:
    return int(dt.datetime.fromisoformat(ts).timestamp()) * 1_000_000_000


def test_zurich_record_publishes_every_state_with_f3411_conventions() -> None:
    pub, got = _bridge(ZURICH)
    s = pub.summary()
    assert (s.published, s.dropped, s.counters) == (30, {}, {"states": 30})
    assert sorted(got) == sorted([U_TURN, CIRCLE])
    rec = _record()
    for flight in rec["flights"]:
        states = got["rid-" + flight["flight_details"]["id"]]
        raw = flight["states"]
        assert [x.seq for x in states] == list(range(len(raw)))
        assert [x.send_time_ns for x in states] == [_ns(r["timestamp"]) for r in raw]
        for x, r in zip(states, raw, strict=True):
            assert (x.lat, x.lon, x.alt) == (r["position"]["lat"], r["position"]["lng"], r["position"]["alt"])
            assert math.hypot(x.v_east, x.v_north) == pytest.approx(r["speed"])
            assert x.v_up == r["vertical_speed"]
            assert (x.accuracy_h, x.accuracy_v, x.speed_accuracy) == ("HAUnknown", "VAUnknown", "SA3mps")
        # InterUSS's track of a state is the bearing to the next one (clockwise from true north) and its
        # vertical speed the climb from the previous one: the velocity the bridge derives must point there
        for a, b in itertools.pairwise(states):
            e, n, u = pymap3d.geodetic2enu(b.lat, b.lon, b.alt, a.lat, a.lon, a.alt)
            bearing = math.degrees(math.atan2(e, n)) % 360
            heading = math.degrees(math.atan2(a.v_east, a.v_north)) % 360
            assert abs((bearing - heading + 180) % 360 - 180) < 0.5, (bearing, heading)
            assert b.v_up == pytest.approx(u, abs=0.01)


def test_first_state_east_and_north_components() -> None:
    _, got = _bridge(ZURICH)
    first = got[U_TURN][0]  # track 162.375..., speed 5: south-south-east
    track = math.radians(162.3752362098515)
    assert (first.v_east, first.v_north) == pytest.approx((5 * math.sin(track), 5 * math.cos(track)))
    assert first.v_east > 0 > first.v_north


INVALID = {
    "invalid_wrong_track.json": "out_of_range",  # track 365
    "invalid_wrong_speed.json": "out_of_range",  # speed -5
    "invalid_wrong_vertical_speed.json": "out_of_range",  # 1e33
    "invalid_no_speed.json": "no_velocity",
    "invalid_no_alt.json": "altitude_datum",
    "invalid_no_timestamp.json": "no_timestamp",
    "invalid_wrong_timestamp.json": "schema",  # "42"
    "invalid_wrong_accuracy_h.json": "schema",  # "WRONG"
}


@pytest.mark.parametrize("name", sorted(INVALID))
def test_interuss_invalid_state_is_dropped_alone(name: str) -> None:
    _, clean = _bridge(ZURICH)
    pub, got = _bridge(DATA / name)
    assert pub.summary().dropped == {INVALID[name]: 1}
    # every other state is published, unchanged; seq has no gap where the bad state was refused
    assert [(x.send_time_ns, x.lat) for x in got[U_TURN]] == [(x.send_time_ns, x.lat) for x in clean[U_TURN][1:]]
    assert [x.seq for x in got[U_TURN]] == list(range(16))
    assert got[CIRCLE] == clean[CIRCLE]


def _state(**over: Any) -> dict[str, Any]:
    s = copy.deepcopy(_record()["flights"][0]["states"][3])
    for k, v in over.items():
        if k.startswith("position_"):
            s["position"][k.removeprefix("position_")] = v
        else:
            s[k] = v
    return s


@pytest.mark.parametrize(
    ("over", "reason"),
    [
        ({"speed": 255}, "no_velocity"),
        ({"vertical_speed": 63}, "no_velocity"),
        ({"track": 361}, "no_velocity"),  # unknown track while moving
        ({"speed": 254.25}, "velocity_saturated"),
        ({"vertical_speed": -62}, "velocity_saturated"),
        ({"position_alt": -1000}, "altitude_datum"),
        ({"position_alt": None, "position_pressure_altitude": 480.0}, "altitude_datum"),
        ({"position_extrapolated": True}, "extrapolated"),
        ({"position_lat": None}, "no_position"),
        ({"position": None}, "no_position"),
        ({"timestamp": "2022-01-01T00:00:04"}, "schema"),  # no time zone
        ({"speed_accuracy": "SA2mps"}, "schema"),
        ({"speed": True}, "schema"),  # implicitdict would coerce these with float()
        ({"speed": "5"}, "schema"),
        ({"position_lat": "47.37"}, "schema"),
        ({"timestamp": 1640995204}, "schema"),  # arrow would read Unix time
    ],
)
def test_refusals(over: dict[str, Any], reason: str) -> None:
    out = decode_state(_state(**over), "injection", "rid-x")
    assert isinstance(out, RidDrop) and out.reason == reason, out


def test_hover_has_unknown_track_and_no_horizontal_velocity() -> None:
    out = decode_state(_state(track=361, speed=0.0, vertical_speed=1.5), "injection", "rid-x")
    assert isinstance(out, VehicleState)
    assert (out.v_east, out.v_north, out.v_up) == (0.0, 0.0, 1.5)


def test_f3411_flavour_time_object_and_polled_repeats() -> None:
    state = _state()
    ts = state["timestamp"]
    state["timestamp"] = {"value": ts.replace("+00:00", "Z"), "format": "RFC3339"}
    response = {"timestamp": state["timestamp"], "flights": [{"id": "f-1", "aircraft_type": "Helicopter"}]}
    response["flights"][0]["current_state"] = state
    bus = InMemoryBus()
    pub = StatePublisher(bus, airspace=AIR, operator_id=OP)
    dec = RidDecoder()
    for _ in range(3):  # a USS polled three times before the drone sends again
        run_bridge(states_of_flights_response(response), pub, threading.Event(), decoder=dec)
    older = copy.deepcopy(response)
    older["flights"][0]["current_state"]["timestamp"]["value"] = "2022-01-01T00:00:00Z"
    run_bridge(states_of_flights_response(older), pub, threading.Event(), decoder=dec)
    s = pub.summary()
    assert s.published == 1 and s.counters["repeated"] == 2 and s.dropped == {"time_backwards": 1}


def test_a_bad_flight_does_not_lose_the_response() -> None:
    good = _state()
    good["timestamp"] = {"value": good["timestamp"], "format": "RFC3339"}
    response = {
        "flights": [
            "not a flight",
            {"id": "bad", "current_state": {"timestamp": {"value": "yesterday"}}},
            {"id": "no-state", "operating_area": {"aircraft_count": 3}},
            {"id": "good", "current_state": good, "simulated": True},
        ]
    }
    pub = StatePublisher(InMemoryBus(), airspace=AIR, operator_id=OP)
    run_bridge(states_of_flights_response(response), pub, threading.Event())
    s = pub.summary()
    assert s.published == 1
    assert s.dropped == {"malformed": 1, "schema": 1}
    assert s.counters["no_current_state"] == 1 and s.counters["simulated_flights"] == 1


def test_jsonl_of_flights_responses_and_garbage_lines(tmp_path: Path) -> None:
    lines = []
    for k, raw in enumerate(_record()["flights"][1]["states"]):
        raw = copy.deepcopy(raw)
        raw["timestamp"] = {"value": raw["timestamp"], "format": "RFC3339"}
        lines.append(json.dumps({"timestamp": raw["timestamp"], "flights": [{"id": "c", "current_state": raw}]}))
        if k == 4:
            lines.append("{not json")
            lines.append('"a string"')
    path = tmp_path / "polls.jsonl"
    path.write_text("\n".join(lines) + "\n")
    pub, got = _bridge(path)
    assert pub.summary().dropped == {"response_malformed": 2}
    assert len(got["rid-c"]) == 13


def test_retime_shifts_every_time_stamp() -> None:
    shift = 123 * 1_000_000_000
    _, clean = _bridge(ZURICH)
    _, moved = _bridge(ZURICH, decoder=RidDecoder(shift_ns=shift))
    assert [x.send_time_ns - shift for x in moved[CIRCLE]] == [x.send_time_ns for x in clean[CIRCLE]]


# --- fuzz -------------------------------------------------------------------------------------------------

_json = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=30),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner, max_size=4),
    max_leaves=12,
)
_FIELDS = ["timestamp", "track", "speed", "vertical_speed", "speed_accuracy", "position", "timestamp_accuracy"]
_POS_FIELDS = ["lat", "lng", "alt", "accuracy_h", "accuracy_v", "extrapolated", "pressure_altitude"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(raw=_json)
def test_fuzz_random_json_never_raises_and_never_publishes_junk(raw: object) -> None:
    for flavour in ("injection", "f3411"):
        out = decode_state(raw, flavour, "rid-x")
        assert isinstance(out, RidDrop | VehicleState)
    pub = StatePublisher(InMemoryBus(), airspace=AIR, operator_id=OP)
    run_bridge(states_of_flights_response(raw), pub, threading.Event())
    assert pub.published == 0


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    k=st.integers(0, 29),
    field=st.sampled_from(_FIELDS + ["position." + f for f in _POS_FIELDS]),
    value=_json | st.floats(-1e6, 1e6),
)
def test_fuzz_mutated_real_states_publish_only_what_they_say(k: int, field: str, value: object) -> None:
    """One field of a real state replaced by anything: no crash; a published state says exactly what the input does."""
    rec = _record()
    states = rec["flights"][0]["states"] + rec["flights"][1]["states"]
    raw = copy.deepcopy(states[k])
    if field.startswith("position."):
        raw["position"][field.removeprefix("position.")] = value
    else:
        raw[field] = value
    bus = InMemoryBus()
    sub = bus.subscribe(keys.states_all(AIR))
    pub = StatePublisher(bus, airspace=AIR, operator_id=OP)
    out = decode_state(raw, "injection", "rid-x")
    if isinstance(out, VehicleState):
        pub.publish(out, assign_seq=True)
    for sample in sub.drain(10):
        s = wire_decode(sample.payload)  # what went out is wire-valid
        pos = raw["position"]
        assert (s.lat, s.lon, s.alt) == (pos["lat"], pos["lng"], pos["alt"])
        assert s.alt != -1000 and not pos.get("extrapolated")
        speed = raw["speed"]
        assert 0 <= speed < 254.25 and math.hypot(s.v_east, s.v_north) == pytest.approx(speed, abs=1e-9)
        if speed >= 0.25:
            assert 0 <= raw["track"] < 360
            heading = math.degrees(math.atan2(s.v_east, s.v_north)) % 360
            assert abs((heading - raw["track"] + 180) % 360 - 180) < 1e-6
        assert s.v_up == raw["vertical_speed"] and abs(s.v_up) < 62
        assert s.send_time_ns == int(np.round(dt.datetime.fromisoformat(str(raw["timestamp"])).timestamp() * 1e9))


def test_polled_states_carry_the_receive_time_so_the_link_meter_measures_source_delay() -> None:
    from utm.bridge.linkstats import LinkMeter

    state = _state()  # 2022-01-01T00:00:04+00:00
    state["timestamp"] = {"value": state["timestamp"], "format": "RFC3339"}
    received = _ns("2022-01-01T00:00:04+00:00") + 700_000_000  # the poll got it 0.7 s after its time stamp
    meter = LinkMeter()
    pub = StatePublisher(InMemoryBus(), airspace=AIR, operator_id=OP, link_meter=meter)
    run_bridge(
        states_of_flights_response({"flights": [{"id": "f", "current_state": state}]}, received), pub, threading.Event()
    )
    (report,) = meter.reports()
    assert (report.delay_basis, report.delay_p50_s) == ("source_time", pytest.approx(0.7))
    # a recording has no receive times: marked, not guessed
    meter2 = LinkMeter()
    pub2 = StatePublisher(InMemoryBus(), airspace=AIR, operator_id=OP, link_meter=meter2)
    run_bridge(read_recording(ZURICH), pub2, threading.Event())
    assert {r.delay_basis for r in meter2.reports()} == {"receive_time"}


def test_recording_forms_are_read_from_the_content(tmp_path: Path) -> None:
    rec = _record()
    one_line = tmp_path / "record-one-line.json"
    one_line.write_text(json.dumps(rec))  # a flight record on one line is not JSON Lines
    assert _bridge(one_line)[0].published == 30
    state = _state()
    state["timestamp"] = {"value": state["timestamp"], "format": "RFC3339"}
    response = {"flights": [{"id": "p", "current_state": state}]}
    pretty = tmp_path / "response.json"
    pretty.write_text(json.dumps(response, indent=2))
    assert _bridge(pretty)[0].published == 1
    broken_first = tmp_path / "polls.jsonl"
    broken_first.write_text("{oops\n" + json.dumps(response) + "\n")
    pub, _ = _bridge(broken_first)
    assert (pub.published, pub.dropped) == (1, {"response_malformed": 1})
    a_list = tmp_path / "list.json"
    a_list.write_text("[1, 2]")
    assert _bridge(a_list)[0].dropped == {"response_malformed": 1}


def test_a_view_f3411_would_refuse_is_refused_at_start() -> None:
    from utm.bridge.rid_source import parse_view

    assert parse_view("47.36,8.48,47.38,8.51") == (47.36, 8.48, 47.38, 8.51)  # ~2.9 km
    for bad in ("47.3,8.4,47.4,8.6", "1,2,3", "91,0,0,0", "x,0,0,0"):
        with pytest.raises(ValueError):
            parse_view(bad)
