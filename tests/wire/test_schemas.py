"""schemas/*.schema.json: valid Draft 2020-12, up to date with the code, and in agreement with msgspec."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import msgspec
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from utm.cli.schemas import render
from utm.wire import WireDecodeError, decode
from utm.wire.schemas import DRAFT, SCHEMA_FILES, export_wire_schemas

SCHEMAS = Path(__file__).resolve().parents[2] / "schemas"
T0 = 1_765_000_000_000_000_000

STATE: dict[str, Any] = {
    "vehicle_id": "uav-1",
    "seq": 3,
    "send_time_ns": T0,
    "lat": 47.3977,
    "lon": 8.5456,
    "alt": 520.0,
    "v_east": 1.0,
    "v_north": 2.0,
    "v_up": 0.0,
    "accuracy_h": "HA3m",
}
ALERT: dict[str, Any] = {
    "alert_id": "a-1",
    "kind": "advisory",
    "ownship_id": "uav-1",
    "obstacle_id": None,
    "e_o_norm": 20.0,
    "radius": 14.3,
    "r_s": 13.3,
    "certificate_id": None,
    "ownship_data_age_s": 0.1,
    "obstacle_data_age_s": None,
    "eval_time_ns": T0,
}
LINK: dict[str, Any] = {
    "vehicle_id": "uav-2",
    "window_s": 10.0,
    "samples": 0,
    "interval_mean_s": None,
    "loss_rate": 1.0,
    "delay_p50_s": None,
    "delay_p99_s": None,
    "delay_max_s": None,
    "stale": True,
    "last_seq": None,
    "measured_at_ns": T0,
}
REJECTION: dict[str, Any] = {
    "key": "utm/v2/zrh/state/op/x",
    "reason_kind": "non_finite",
    "detail": "Number out of range",
    "received_at_ns": T0,
    "payload_size": 120,
}

GOOD: dict[str, list[dict[str, Any]]] = {
    "vehicle_state.schema.json": [STATE, {k: v for k, v in STATE.items() if k != "accuracy_h"}],
    "state_batch.schema.json": [{"fleet": "f", "states": [STATE, {**STATE, "seq": 4}]}, {"fleet": "f", "states": []}],
    "alert.schema.json": [ALERT, {**ALERT, "kind": "assumption_violated", "assumption": "delay", "measured": 0.8}],
    "link_report.schema.json": [LINK],
    "rejection.schema.json": [REJECTION],
}
BAD: dict[str, list[dict[str, Any]]] = {
    "vehicle_state.schema.json": [
        {**STATE, "lat": 90.01},
        {**STATE, "extra": 1},
        {**STATE, "vehicle_id": "a/b"},
        {**STATE, "seq": -1},
        {**STATE, "accuracy_h": "HA2m"},
        {**STATE, "alt": "high"},
        {k: v for k, v in STATE.items() if k != "lon"},
    ],
    "state_batch.schema.json": [{"fleet": "f", "states": [{**STATE, "v_up": 1e6}]}, {"states": []}],
    "alert.schema.json": [{**ALERT, "kind": "panic"}, {**ALERT, "e_o_norm": -1.0}, {**ALERT, "assumption": "rain"}],
    "link_report.schema.json": [{**LINK, "loss_rate": 1.5}, {**LINK, "stale": "no"}],
    "rejection.schema.json": [{**REJECTION, "reason_kind": "Not A Kind"}],
}


def load(name: str) -> dict[str, Any]:
    return json.loads((SCHEMAS / name).read_text(encoding="utf-8"))  # type: ignore[no-any-return]


def test_checked_in_files_are_what_the_code_generates() -> None:
    for name, doc in export_wire_schemas().items():
        assert (SCHEMAS / name).read_text(encoding="utf-8") == render(doc), f"run `make schemas`: {name}"


@pytest.mark.parametrize("name", sorted(SCHEMA_FILES))
def test_each_file_is_a_self_contained_draft_2020_12_schema(name: str) -> None:
    doc = load(name)
    jsonschema.Draft202012Validator.check_schema(doc)
    assert doc["$schema"] == DRAFT
    assert doc["$id"].startswith("urn:utm:wire:v1:")
    assert doc["title"].startswith("utm/v1 ")
    assert doc["description"]
    assert doc["type"] == "object"
    assert doc["additionalProperties"] is False
    # No reference leaves the document.
    refs = [m for m in json.dumps(doc).split('"$ref": ')[1:]]
    assert all(r.startswith('"#/$defs/') for r in refs)


@pytest.mark.parametrize("name", sorted(SCHEMA_FILES))
def test_schema_and_msgspec_agree_on_good_and_bad_samples(name: str) -> None:
    validator = jsonschema.Draft202012Validator(load(name), format_checker=jsonschema.FormatChecker())
    type_ = SCHEMA_FILES[name]
    for sample in GOOD[name]:
        validator.validate(sample)
        decode(json.dumps(sample).encode(), type_)  # type: ignore[type-var]
    for sample in BAD[name]:
        assert not validator.is_valid(sample), sample
        with pytest.raises(WireDecodeError):
            decode(json.dumps(sample).encode(), type_)  # type: ignore[type-var]


def test_encoded_messages_validate_against_their_schema() -> None:
    state = msgspec.convert(STATE, SCHEMA_FILES["vehicle_state.schema.json"])
    jsonschema.validate(json.loads(msgspec.json.encode(state)), load("vehicle_state.schema.json"))


def test_known_difference_integral_floats_for_integers() -> None:
    # JSON Schema's "integer" accepts 3.0; msgspec does not.  The code is the stricter of the two,
    # so a payload the decoder accepts is always schema-valid, not the other way round.
    sample = {**STATE, "seq": 3.0}
    assert jsonschema.Draft202012Validator(load("vehicle_state.schema.json")).is_valid(sample)
    with pytest.raises(WireDecodeError):
        decode(json.dumps(sample).encode(), SCHEMA_FILES["vehicle_state.schema.json"])  # type: ignore[type-var]


def test_pattern_means_the_same_in_python_and_ecma_regex() -> None:
    # Python's `$` also matches before a final newline; ECMA-262's does not.
    sample = {**STATE, "vehicle_id": "uav-1\n"}
    assert not jsonschema.Draft202012Validator(load("vehicle_state.schema.json")).is_valid(sample)
    with pytest.raises(WireDecodeError):
        decode(json.dumps(sample).encode(), SCHEMA_FILES["vehicle_state.schema.json"])  # type: ignore[type-var]


_STATE_VALIDATOR = jsonschema.Draft202012Validator(load("vehicle_state.schema.json"))
_INT_FIELDS = {"seq", "send_time_ns"}
_values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**64), 2**64),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=80),
    st.sampled_from(["HA3m", "VA10m", "SA1mps", "HAUnknown", "uav-2", "a/b", "x\n"]),
    st.lists(st.integers(), max_size=2),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@settings(max_examples=300, deadline=None)
@given(
    field=st.sampled_from([*STATE, "accuracy_v", "speed_accuracy", "unknown_field"]),
    value=_values,
    delete=st.booleans(),
)
def test_schema_and_msgspec_agree_on_random_mutations(field: str, value: object, delete: bool) -> None:
    doc = dict(STATE)
    if delete:
        doc.pop(field, None)
    else:
        doc[field] = value
    if field in _INT_FIELDS and isinstance(value, float) and value.is_integer():
        return  # the documented difference (test_known_difference_integral_floats_for_integers)
    by_schema = _STATE_VALIDATOR.is_valid(doc)
    try:
        decode(json.dumps(doc).encode(), SCHEMA_FILES["vehicle_state.schema.json"])  # type: ignore[type-var]
        by_decoder = True
    except WireDecodeError:
        by_decoder = False
    assert by_schema == by_decoder, doc
