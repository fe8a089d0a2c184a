"""Key space v2: builders, wildcards that Zenoh matches as intended, parser, v1 reading, hostile chunks refused."""

from __future__ import annotations

import pytest
import zenoh

from utm.wire import keys
from utm.wire.keys import InvalidKeyError, ParsedKey, parse_key, parse_v1_key, upgrade_v1_key


def test_builders_follow_the_documented_layout() -> None:
    assert keys.VERSION == "v2"
    assert keys.state_key("zrh", "op-a", "uav-1") == "utm/v2/zrh/state/op-a/uav-1"
    assert keys.batch_key("zrh", "op-a", "fleet.a") == "utm/v2/zrh/batch/op-a/fleet.a"
    assert keys.alert_key("zrh", "op-a", "uav-1", "uav-2") == "utm/v2/zrh/alerts/op-a/uav-1/uav-2"
    assert keys.alert_key("zrh", "op-a", "uav-1", None) == "utm/v2/zrh/alerts/op-a/uav-1/_"
    assert keys.link_key("zrh", "op-b", "uav-2") == "utm/v2/zrh/links/op-b/uav-2"
    assert keys.truth_key("zrh", "sim", "uav-1") == "utm/v2/zrh/truth/sim/uav-1"


@pytest.mark.parametrize(
    ("wildcard", "matches", "misses"),
    [
        (keys.states_all("zrh"), keys.state_key("zrh", "o", "a"), keys.state_key("other", "o", "a")),
        (keys.states_all("zrh"), keys.state_key("zrh", "o", "a"), keys.truth_key("zrh", "o", "a")),
        (keys.batches_all("zrh"), keys.batch_key("zrh", "o", "f"), keys.state_key("zrh", "o", "f")),
        (keys.alerts_all("zrh"), keys.alert_key("zrh", "o", "a", None), keys.link_key("zrh", "o", "a")),
        (
            keys.alerts_for_ownship("zrh", "o", "a"),
            keys.alert_key("zrh", "o", "a", "b"),
            keys.alert_key("zrh", "o", "b", "a"),
        ),
        (
            keys.alerts_for_operator("zrh", "o"),
            keys.alert_key("zrh", "o", "a", "b"),
            keys.alert_key("zrh", "p", "a", "b"),
        ),
        (keys.states_for_operator("zrh", "o"), keys.state_key("zrh", "o", "a"), keys.state_key("zrh", "p", "a")),
        (keys.batches_for_operator("zrh", "o"), keys.batch_key("zrh", "o", "f"), keys.batch_key("zrh", "p", "f")),
        (keys.links_for_operator("zrh", "o"), keys.link_key("zrh", "o", "a"), keys.link_key("zrh", "p", "a")),
        (keys.truth_for_operator("zrh", "o"), keys.truth_key("zrh", "o", "a"), keys.state_key("zrh", "o", "a")),
        (keys.kind_for_operator("zrh", "state", "o"), keys.state_key("zrh", "o", "a"), keys.state_key("zrh", "p", "a")),
        (keys.links_all("zrh"), keys.link_key("zrh", "o", "a"), keys.state_key("zrh", "o", "a")),
        (keys.truth_all("zrh"), keys.truth_key("zrh", "o", "a"), keys.state_key("zrh", "o", "a")),
        (keys.airspace_all("zrh"), keys.alert_key("zrh", "o", "a", "b"), keys.state_key("zrh2", "o", "a")),
        (keys.states_all("zrh"), keys.state_key("zrh", "o", "a"), "utm/v1/zrh/state/a"),
    ],
)
def test_wildcards_match_with_zenohs_own_semantics(wildcard: str, matches: str, misses: str) -> None:
    ke = zenoh.KeyExpr(wildcard)
    assert ke.intersects(zenoh.KeyExpr(matches))
    assert not ke.intersects(zenoh.KeyExpr(misses))


def test_an_operator_rule_covers_every_vehicle_and_no_other_operator() -> None:
    """What the router's ACL relies on: one key expression per operator and kind, none per vehicle."""
    mine = zenoh.KeyExpr(keys.kind_for_operator("zrh", "state", "op-a"))
    for vid in ("uav-1", "new-vehicle-9", "x.y_z"):
        assert mine.includes(zenoh.KeyExpr(keys.state_key("zrh", "op-a", vid)))
        assert not mine.intersects(zenoh.KeyExpr(keys.state_key("zrh", "op-b", vid)))
    assert not mine.intersects(zenoh.KeyExpr(keys.batch_key("zrh", "op-a", "f")))


def test_monitor_subscriptions_never_see_truth() -> None:
    truth = zenoh.KeyExpr(keys.truth_key("zrh", "sim", "uav-1"))
    for sub in (keys.states_all("zrh"), keys.batches_all("zrh")):
        assert not zenoh.KeyExpr(sub).intersects(truth)


def test_every_built_key_is_a_canonical_zenoh_key() -> None:
    for key in (
        keys.state_key("a", "o", "b"),
        keys.alert_key("a", "o", "b", None),
        keys.batch_key("a-1", "o.1", "F_2.x"),
    ):
        assert str(zenoh.KeyExpr(key)) == key


_BUILDERS = {"state": keys.state_key, "batch": keys.batch_key, "links": keys.link_key, "truth": keys.truth_key}


@pytest.mark.parametrize(
    "key",
    [
        keys.state_key("zrh", "op-a", "uav-1"),
        keys.batch_key("zrh", "op-a", "fleet-a"),
        keys.alert_key("zrh", "op-a", "uav-1", "uav-2"),
        keys.alert_key("zrh", "op-a", "uav-1", None),
        keys.link_key("zrh", "op-a", "uav-1"),
        keys.truth_key("zrh", "op-a", "uav-1"),
    ],
)
def test_parse_inverts_the_builders(key: str) -> None:
    parsed = parse_key(key)
    assert parsed.operator == "op-a"
    if parsed.kind == "alerts":
        assert keys.alert_key(parsed.airspace, "op-a", parsed.ids[0] or "", parsed.ids[1]) == key
    else:
        assert _BUILDERS[parsed.kind](parsed.airspace, "op-a", parsed.ids[0] or "") == key


def test_parse_result() -> None:
    assert parse_key("utm/v2/zrh/alerts/o/a/_") == ParsedKey("zrh", "alerts", "o", ("a", None))
    assert parse_key("utm/v2/zrh/state/o/uav-1") == ParsedKey("zrh", "state", "o", ("uav-1",))


@pytest.mark.parametrize(
    "key",
    [
        "utm/v1/zrh/state/a",
        "utm/v3/zrh/state/o/a",
        "other/v2/zrh/state/o/a",
        "utm/v2/zrh/state/o",
        "utm/v2/zrh/state",
        "utm/v2/zrh/state/o/a/b",
        "utm/v2/zrh/alerts/o/a",
        "utm/v2/zrh/weather/o/a",
        "utm/v2/zrh/state/o/*",
        "utm/v2/zrh/state/*/a",
        "utm/v2/*/state/o/a",
        "utm/v2/zrh/state/o/$*",
        "utm/v2/zrh/state/_/a",
        "utm/v2/zrh/state/o/_",
        "",
    ],
)
def test_parse_refuses_keys_outside_the_space(key: str) -> None:
    with pytest.raises(InvalidKeyError):
        parse_key(key)


def test_v1_keys_of_old_recordings_are_read_and_upgraded() -> None:
    assert parse_v1_key("utm/v1/zrh/state/uav-1") == ParsedKey("zrh", "state", None, ("uav-1",))
    assert parse_v1_key("utm/v1/zrh/alerts/a/_") == ParsedKey("zrh", "alerts", None, ("a", None))
    assert upgrade_v1_key("utm/v1/zrh/state/uav-1", "old") == keys.state_key("zrh", "old", "uav-1")
    assert upgrade_v1_key("utm/v1/zrh/batch/f", "old") == keys.batch_key("zrh", "old", "f")
    assert upgrade_v1_key("utm/v1/zrh/alerts/a/b", "old") == keys.alert_key("zrh", "old", "a", "b")
    for bad in ("utm/v2/zrh/state/o/a", "utm/v1/zrh/state/a/b", "utm/v1/zrh/state/*"):
        with pytest.raises(InvalidKeyError):
            parse_v1_key(bad)


@pytest.mark.parametrize("chunk", ["", "a/b", "*", "**", "a*", "$*", "a?b", "a#b", "@x", "_", "-a", "a b", "é", "a\n"])
def test_builders_refuse_unsafe_chunks(chunk: str) -> None:
    with pytest.raises(InvalidKeyError) as info:
        keys.state_key("zrh", "op", chunk)
    assert info.value.field == "vehicle_id"
    with pytest.raises(InvalidKeyError) as info:
        keys.state_key("zrh", chunk, "uav-1")
    assert info.value.field == "operator_id"
    with pytest.raises(InvalidKeyError) as info:
        keys.states_for_operator("zrh", chunk)
    assert info.value.field == "operator_id"
    with pytest.raises(InvalidKeyError) as info:
        keys.states_all(chunk)
    assert info.value.field == "airspace"
