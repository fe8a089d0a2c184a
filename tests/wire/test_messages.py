"""Wire messages: round trips, and every kind of bad payload refused with its reason kind."""

from __future__ import annotations

import json

import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from utm.errors import DomainError
from utm.wire import (
    ALERT_KINDS,
    MALFORMED,
    NON_FINITE,
    SCHEMA,
    TOO_LARGE,
    Alert,
    LinkReport,
    Rejection,
    StateBatch,
    VehicleState,
    WireDecodeError,
    decode,
    decode_alert,
    decode_batch,
    decode_link_report,
    decode_rejection,
    decode_state,
    encode,
)

T0 = 1_765_000_000_000_000_000


def state(**over: object) -> VehicleState:
    fields: dict[str, object] = dict(
        vehicle_id="uav-1",
        seq=7,
        send_time_ns=T0,
        lat=47.3977,
        lon=8.5456,
        alt=520.25,
        v_east=3.0,
        v_north=-4.0,
        v_up=0.5,
        accuracy_h="HA3m",
        accuracy_v="VA10m",
        speed_accuracy="SA1mps",
    )
    fields.update(over)
    return VehicleState(**fields)  # type: ignore[arg-type]


def alert(**over: object) -> Alert:
    fields: dict[str, object] = dict(
        alert_id="a-1",
        kind="violation",
        ownship_id="uav-1",
        obstacle_id="uav-2",
        e_o_norm=10.5,
        radius=14.3,
        r_s=13.3,
        certificate_id="cert-42",
        ownship_data_age_s=0.05,
        obstacle_data_age_s=0.31,
        eval_time_ns=T0,
        detail="||e_o|| 10.5 m < r_s + r_o 14.3 m",
    )
    fields.update(over)
    return Alert(**fields)  # type: ignore[arg-type]


def link_report() -> LinkReport:
    return LinkReport(
        vehicle_id="uav-2",
        window_s=10.0,
        samples=95,
        interval_mean_s=0.105,
        loss_rate=0.05,
        delay_p50_s=0.02,
        delay_p99_s=0.09,
        delay_max_s=0.11,
        stale=False,
        last_seq=1234,
        measured_at_ns=T0,
    )


def raw(msg: msgspec.Struct) -> dict[str, object]:
    return json.loads(encode(msg))  # type: ignore[arg-type, no-any-return]


def payload(doc: object) -> bytes:
    return json.dumps(doc).encode()


def test_every_message_round_trips() -> None:
    batch = StateBatch(fleet="fleet-a", states=[state(), state(vehicle_id="uav-2", seq=0, accuracy_h=None)])
    rejection = Rejection(
        key="utm/v2/x/state/op/a", reason_kind="schema", detail="d", received_at_ns=T0, payload_size=3
    )
    assert decode_state(encode(state())) == state()
    assert decode_batch(encode(batch)) == batch
    assert decode_alert(encode(alert())) == alert()
    assert decode_alert(encode(alert(kind="clear", obstacle_id=None, e_o_norm=None))).obstacle_id is None
    assert decode_link_report(encode(link_report())) == link_report()
    assert decode_rejection(encode(rejection)) == rejection


def test_assumption_violated_alert_carries_measured_and_certified() -> None:
    a = alert(kind="assumption_violated", assumption="loss", measured=0.4, certified=0.1, e_o_norm=None)
    back = decode_alert(encode(a))
    assert (back.assumption, back.measured, back.certified) == ("loss", 0.4, 0.1)
    assert set(ALERT_KINDS) == {"advisory", "violation", "clear", "uncertified", "assumption_violated"}


def test_optional_accuracy_is_omitted_on_the_wire() -> None:
    doc = raw(state(accuracy_h=None, accuracy_v=None, speed_accuracy=None))
    assert "accuracy_h" not in doc and "speed_accuracy" not in doc
    assert decode_state(payload(doc)).accuracy_h is None


finite = st.floats(allow_nan=False, allow_infinity=False)


@given(
    vehicle_id=st.from_regex(r"\A[A-Za-z0-9][A-Za-z0-9._-]{0,63}\Z"),
    seq=st.integers(0, 2**63 - 1),
    t=st.integers(0, 2**63 - 1),
    lat=st.floats(-90, 90),
    lon=st.floats(-180, 180),
    alt=st.floats(-500, 100_000),
    v=st.tuples(*[st.floats(-1000, 1000)] * 3),
)
def test_any_valid_state_round_trips_exactly(
    vehicle_id: str, seq: int, t: int, lat: float, lon: float, alt: float, v: tuple[float, float, float]
) -> None:
    s = VehicleState(vehicle_id, seq, t, lat, lon, alt, *v)
    assert decode_state(encode(s)) == s


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        (b"", MALFORMED),
        (b"\xff\xfe", MALFORMED),
        (b'{"vehicle_id": "uav-1", "seq"', MALFORMED),
        (b'{"seq": 1,,}', MALFORMED),
        (b"not json", MALFORMED),
        (b"[]", SCHEMA),
        (b"null", SCHEMA),
        (b"{}", SCHEMA),
    ],
)
def test_garbage_is_refused_by_kind(text: bytes, kind: str) -> None:
    with pytest.raises(WireDecodeError) as info:
        decode_state(text)
    assert info.value.reason_kind == kind
    assert isinstance(info.value, DomainError)


@pytest.mark.parametrize("field", ["lat", "lon", "alt", "v_east", "v_north", "v_up"])
@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity", "1e999", "-1e400"])
def test_non_finite_numbers_are_refused_as_non_finite(field: str, token: str) -> None:
    text = json.dumps(raw(state())).replace(f'"{field}": {raw(state())[field]}', f'"{field}": {token}')
    assert token in text
    with pytest.raises(WireDecodeError) as info:
        decode_state(text.encode())
    assert info.value.reason_kind == NON_FINITE


def test_non_finite_inside_a_batch_is_non_finite() -> None:
    doc = {"fleet": "f", "states": [raw(state()), {**raw(state()), "alt": float("nan")}]}
    with pytest.raises(WireDecodeError) as info:
        decode_batch(json.dumps(doc).encode())  # the stdlib writes NaN
    assert info.value.reason_kind == NON_FINITE


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"lattitude": 47.0}, "$.lattitude"),  # unknown (misspelt) field
        ({"lat": "47.0"}, "$.lat"),  # wrong type
        ({"lat": 90.5}, "$.lat"),  # out of range
        ({"lon": -180.1}, "$.lon"),
        ({"alt": -1000.0}, "$.alt"),  # F3411 "unknown" altitude
        ({"v_up": 1e4}, "$.v_up"),
        ({"seq": -1}, "$.seq"),
        ({"seq": 1.5}, "$.seq"),
        ({"seq": 2**63}, "$.seq"),
        ({"send_time_ns": True}, "$.send_time_ns"),
        ({"vehicle_id": "uav/1"}, "$.vehicle_id"),  # would widen a key expression
        ({"vehicle_id": "*"}, "$.vehicle_id"),
        ({"vehicle_id": "@admin"}, "$.vehicle_id"),
        ({"vehicle_id": ""}, "$.vehicle_id"),
        ({"vehicle_id": "x" * 65}, "$.vehicle_id"),
        ({"accuracy_h": "HA2m"}, "$.accuracy_h"),  # not an F3411 category
    ],
)
def test_wrong_schema_is_refused_as_schema(change: dict[str, object], field: str) -> None:
    with pytest.raises(WireDecodeError) as info:
        decode_state(payload({**raw(state()), **change}))
    assert info.value.reason_kind == SCHEMA
    assert info.value.field == field


def test_missing_field_names_it() -> None:
    doc = raw(state())
    del doc["lat"]
    with pytest.raises(WireDecodeError) as info:
        decode_state(payload(doc))
    assert (info.value.reason_kind, info.value.field) == (SCHEMA, "$.lat")


def test_an_alert_on_a_state_key_is_a_schema_error() -> None:
    with pytest.raises(WireDecodeError) as info:
        decode_state(encode(alert()))
    assert info.value.reason_kind == SCHEMA


def test_unknown_alert_kind_is_refused() -> None:
    with pytest.raises(WireDecodeError) as info:
        decode_alert(payload({**raw(alert()), "kind": "panic"}))
    assert info.value.reason_kind == SCHEMA


def test_too_large_is_checked_before_parsing() -> None:
    big = encode(StateBatch(fleet="f", states=[state(seq=i) for i in range(100)]))
    with pytest.raises(WireDecodeError) as info:
        decode(big, StateBatch, max_bytes=1000)
    assert info.value.reason_kind == TOO_LARGE
    assert len(decode(big, StateBatch, max_bytes=len(big)).states) == 100


def test_encode_refuses_what_receivers_would_refuse() -> None:
    with pytest.raises(WireDecodeError) as info:
        encode(state(alt=float("nan")))
    assert info.value.reason_kind == NON_FINITE
    with pytest.raises(WireDecodeError) as info:
        encode(state(lat=91.0))
    assert info.value.reason_kind == SCHEMA
    # The unchecked fast path writes it anyway (null), and the receiver refuses it.
    with pytest.raises(WireDecodeError):
        decode_state(encode(state(alt=float("inf")), validate=False))


def test_structs_are_frozen() -> None:
    with pytest.raises(AttributeError):
        state().lat = 0.0  # type: ignore[misc]
