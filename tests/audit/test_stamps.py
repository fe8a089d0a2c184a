"""The publish time of a raw payload is its sender's time stamp, as a JSON reader sees it, or the receive time."""

from __future__ import annotations

import numpy as np
import pytest

from tests.audit.conftest import AIRSPACE, T0, alert, state
from utm.audit.stamps import publish_time_ns, publish_times_ns
from utm.wire import LinkReport, StateBatch, encode, keys

RECV = T0 + 999


def test_each_kind_gives_its_senders_field() -> None:
    s = state("a", 3, T0 + 5)
    assert publish_time_ns(keys.state_key(AIRSPACE, "op", "a"), encode(s), RECV) == T0 + 5
    assert publish_time_ns(keys.truth_key(AIRSPACE, "op", "a"), encode(s), RECV) == T0 + 5
    batch = StateBatch("gw", [state("a", 1, T0 + 7), state("b", 1, T0 + 3)])
    assert publish_time_ns(keys.batch_key(AIRSPACE, "op", "gw"), encode(batch), RECV) == T0 + 7  # the first state's
    a = alert("violation", T0 + 11, 3.0, 4.0)
    assert publish_time_ns(keys.alert_key(AIRSPACE, "op", "a", "b"), encode(a), RECV) == T0 + 11
    link = LinkReport("a", 5.0, 50, 0.1, 0.0, 0.01, 0.02, 0.03, False, 49, T0 + 13)
    assert publish_time_ns(keys.link_key(AIRSPACE, "op", "a"), encode(link), RECV) == T0 + 13


def test_the_field_is_read_as_json_not_as_a_byte_pattern() -> None:
    key = keys.state_key(AIRSPACE, "op", "a")
    # the same bytes inside a string value are not the field
    assert publish_time_ns(key, b'{"note": "\\"send_time_ns\\": 5", "send_time_ns": 42}', RECV) == 42
    assert publish_time_ns(key, b'{"note": "\\"send_time_ns\\": 5"}', RECV) == RECV


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"not json",
        b"[1, 2]",
        b'{"send_time_ns": "123"}',
        b'{"send_time_ns": 1.5}',
        b'{"send_time_ns": -1}',
        b'{"send_time_ns": 9223372036854775808}',
        b'{"send_time_ns": 123',
        b'{"seq": 1}',
    ],
)
def test_no_readable_time_falls_back_to_the_receive_time(payload: bytes) -> None:
    assert publish_time_ns(keys.state_key(AIRSPACE, "op", "a"), payload, RECV) == RECV


def test_keys_without_a_senders_field_use_the_receive_time() -> None:
    payload = b'{"send_time_ns": 5}'
    assert publish_time_ns(f"utm/v2/{AIRSPACE}/audit/clock", payload, RECV) == RECV
    assert publish_time_ns("elsewhere", payload, RECV) == RECV
    assert publish_time_ns(keys.batch_key(AIRSPACE, "op", "gw"), b'{"fleet_id": "gw", "states": []}', RECV) == RECV


_BAD_STATE_PAYLOADS = [
    b"not json",
    b'{"send_time_ns": "123"}',
    b'{"send_time_ns": -1}',
    b'{"send_time_ns": 9223372036854775808}',
    b'{"seq": 1}',
]


@pytest.mark.parametrize("bad", [None, *_BAD_STATE_PAYLOADS])
@pytest.mark.parametrize("mixed_kinds", [False, True])
def test_a_batch_reads_the_same_stamps_as_one_message_at_a_time(bad: bytes | None, mixed_kinds: bool) -> None:
    """publish_times_ns (one decode per kind-uniform batch, in C) agrees with publish_time_ns on every message."""
    rows = [(keys.state_key(AIRSPACE, "op", f"v{i}"), encode(state(f"v{i}", i, T0 + i))) for i in range(20)]
    if bad is not None:
        rows.insert(7, (keys.state_key(AIRSPACE, "op", "x"), bad))
    if mixed_kinds:
        rows.append((keys.alert_key(AIRSPACE, "op", "a", "b"), encode(alert("violation", T0 + 11, 3.0, 4.0))))
        rows.append((f"utm/v2/{AIRSPACE}/audit/clock", b'{"send_time_ns": 5}'))
    defaults = np.arange(len(rows), dtype=np.uint64) + np.uint64(RECV)
    got = publish_times_ns([k for k, _ in rows], [p for _, p in rows], defaults)
    one_by_one = [publish_time_ns(k, p, int(d)) for (k, p), d in zip(rows, defaults.tolist(), strict=True)]
    assert got.dtype == np.uint64 and got.tolist() == one_by_one
    assert got[0] == T0  # and the stamps are the senders' (not all defaults)
