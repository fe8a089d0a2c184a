"""F3411 accuracy categories -> b and v_b (DESIGN.md §3)."""

from __future__ import annotations

import math
import typing

import pytest

from utm.errors import DomainError
from utm.wire import HorizontalAccuracy, SpeedAccuracy, VerticalAccuracy
from utm.wire.accuracy import (
    HORIZONTAL_BOUND_M,
    SPEED_BOUND_MPS,
    VERTICAL_BOUND_M,
    b_from_accuracy,
    v_b_from_accuracy,
)


def test_known_values() -> None:
    assert b_from_accuracy("HA1m") == 1.0
    assert b_from_accuracy("HA3m") == 3.0
    assert b_from_accuracy("HA30m") == 30.0
    assert b_from_accuracy("HA005NM") == pytest.approx(92.6)
    assert b_from_accuracy("HA10NM") == pytest.approx(18_520.0)
    assert v_b_from_accuracy("SA03mps") == 0.3
    assert v_b_from_accuracy("SA10mps") == 10.0
    assert b_from_accuracy("HA3m", "VA10m") == pytest.approx(math.hypot(3.0, 10.0))


@pytest.mark.parametrize(
    ("enum", "table"),
    [(HorizontalAccuracy, HORIZONTAL_BOUND_M), (VerticalAccuracy, VERTICAL_BOUND_M), (SpeedAccuracy, SPEED_BOUND_MPS)],
)
def test_every_bounded_category_has_a_bound_and_only_those(enum: object, table: dict[str, float]) -> None:
    names = set(typing.get_args(enum))
    unbounded = {n for n in names if n.endswith(("Unknown", "Plus"))}
    assert set(table) == names - unbounded
    assert len(unbounded) == 2
    # Tighter category name, smaller bound: the F3411 order is preserved.
    ordered = [n for n in typing.get_args(enum) if n in table]
    assert [table[n] for n in ordered] == sorted(table.values(), reverse=True)


@pytest.mark.parametrize("category", ["HAUnknown", "HA10NMPlus", None, "HA2m"])
def test_unbounded_horizontal_cannot_be_certified(category: str | None) -> None:
    with pytest.raises(DomainError) as info:
        b_from_accuracy(category)
    assert info.value.field == "accuracy_h"


@pytest.mark.parametrize("category", ["VAUnknown", "VA150mPlus"])
def test_unbounded_vertical_cannot_be_certified(category: str) -> None:
    with pytest.raises(DomainError) as info:
        b_from_accuracy("HA1m", category)
    assert info.value.field == "accuracy_v"


@pytest.mark.parametrize("category", ["SAUnknown", "SA10mpsPlus", None])
def test_unbounded_speed_cannot_be_certified(category: str | None) -> None:
    with pytest.raises(DomainError) as info:
        v_b_from_accuracy(category)
    assert info.value.field == "speed_accuracy"
