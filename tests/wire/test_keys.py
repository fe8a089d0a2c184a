"""Key space: builders, wildcards that Zenoh matches as intended, parser, and hostile chunks refused."""

from __future__ import annotations

import pytest
import zenoh

from utm.wire import keys
from utm.wire.keys import InvalidKeyError, ParsedKey, parse_key


def test_builders_follow_the_documented_layout() -> None:
    assert keys.state_key("zrh", "uav-1") == "utm/v1/zrh/state/uav-1"
    assert keys.batch_key("zrh", "fleet.a") == "utm/v1/zrh/batch/fleet.a"
    assert keys.alert_key("zrh", "uav-1", "uav-2") == "utm/v1/zrh/alerts/uav-1/uav-2"
    assert keys.alert_key("zrh", "uav-1", None) == "utm/v1/zrh/alerts/uav-1/_"
    assert keys.link_key("zrh", "uav-2") == "utm/v1/zrh/links/uav-2"
    assert keys.truth_key("zrh", "uav-1") == "utm/v1/zrh/truth/uav-1"


@pytest.mark.parametrize(
    ("wildcard", "matches", "misses"),
    [
        (keys.states_all("zrh"), keys.state_key("zrh", "a"), keys.state_key("other", "a")),
        (keys.states_all("zrh"), keys.state_key("zrh", "a"), keys.truth_key("zrh", "a")),
        (keys.batches_all("zrh"), keys.batch_key("zrh", "f"), keys.state_key("zrh", "f")),
        (keys.alerts_all("zrh"), keys.alert_key("zrh", "a", None), keys.link_key("zrh", "a")),
        (keys.alerts_for_ownship("zrh", "a"), keys.alert_key("zrh", "a", "b"), keys.alert_key("zrh", "b", "a")),
        (keys.links_all("zrh"), keys.link_key("zrh", "a"), keys.state_key("zrh", "a")),
        (keys.truth_all("zrh"), keys.truth_key("zrh", "a"), keys.state_key("zrh", "a")),
        (keys.airspace_all("zrh"), keys.alert_key("zrh", "a", "b"), keys.state_key("zrh2", "a")),
    ],
)
def test_wildcards_match_with_zenohs_own_semantics(wildcard: str, matches: str, misses: str) -> None:
    ke = zenoh.KeyExpr(wildcard)
    assert ke.intersects(zenoh.KeyExpr(matches))
    assert not ke.intersects(zenoh.KeyExpr(misses))


def test_monitor_subscriptions_never_see_truth() -> None:
    truth = zenoh.KeyExpr(keys.truth_key("zrh", "uav-1"))
    for sub in (keys.states_all("zrh"), keys.batches_all("zrh")):
        assert not zenoh.KeyExpr(sub).intersects(truth)


def test_every_built_key_is_a_canonical_zenoh_key() -> None:
    for key in (keys.state_key("a", "b"), keys.alert_key("a", "b", None), keys.batch_key("a-1", "F_2.x")):
        assert str(zenoh.KeyExpr(key)) == key


@pytest.mark.parametrize(
    "key",
    [
        keys.state_key("zrh", "uav-1"),
        keys.batch_key("zrh", "fleet-a"),
        keys.alert_key("zrh", "uav-1", "uav-2"),
        keys.alert_key("zrh", "uav-1", None),
        keys.link_key("zrh", "uav-1"),
        keys.truth_key("zrh", "uav-1"),
    ],
)
def test_parse_inverts_the_builders(key: str) -> None:
    parsed = parse_key(key)
    rebuilt = {
        "state": keys.state_key,
        "batch": keys.batch_key,
        "links": keys.link_key,
        "truth": keys.truth_key,
    }
    if parsed.kind == "alerts":
        assert keys.alert_key(parsed.airspace, parsed.ids[0] or "", parsed.ids[1]) == key
    else:
        assert rebuilt[parsed.kind](parsed.airspace, parsed.ids[0] or "") == key


def test_parse_result() -> None:
    assert parse_key("utm/v1/zrh/alerts/a/_") == ParsedKey("zrh", "alerts", ("a", None))
    assert parse_key("utm/v1/zrh/state/uav-1") == ParsedKey("zrh", "state", ("uav-1",))


@pytest.mark.parametrize(
    "key",
    [
        "utm/v2/zrh/state/a",
        "other/v1/zrh/state/a",
        "utm/v1/zrh/state",
        "utm/v1/zrh/state/a/b",
        "utm/v1/zrh/alerts/a",
        "utm/v1/zrh/weather/a",
        "utm/v1/zrh/state/*",
        "utm/v1/*/state/a",
        "utm/v1/zrh/state/$*",
        "utm/v1/zrh/state/_",
        "",
    ],
)
def test_parse_refuses_keys_outside_the_space(key: str) -> None:
    with pytest.raises(InvalidKeyError):
        parse_key(key)


@pytest.mark.parametrize("chunk", ["", "a/b", "*", "**", "a*", "$*", "a?b", "a#b", "@x", "_", "-a", "a b", "é", "a\n"])
def test_builders_refuse_unsafe_chunks(chunk: str) -> None:
    with pytest.raises(InvalidKeyError) as info:
        keys.state_key("zrh", chunk)
    assert info.value.field == "vehicle_id"
    with pytest.raises(InvalidKeyError) as info:
        keys.states_all(chunk)
    assert info.value.field == "airspace"
