"""Clopper-Pearson intervals against closed forms and published values."""

import pytest

from utm.errors import DomainError
from utm.paper.stats import clopper_pearson


def test_zero_events_has_closed_form_upper_end() -> None:
    p = clopper_pearson(0, 10)
    assert p.low == 0.0
    assert p.high == pytest.approx(1 - 0.025 ** (1 / 10), rel=1e-12)


def test_all_events_mirror_zero_events() -> None:
    p = clopper_pearson(10, 10)
    assert p.high == 1.0
    assert p.low == pytest.approx(0.025 ** (1 / 10), rel=1e-12)


def test_textbook_value() -> None:
    # 5 of 10: the exact 95 % interval is (0.1871, 0.8129) (e.g. Agresti & Coull 1998, Table 1).
    p = clopper_pearson(5, 10)
    assert (round(p.low, 4), round(p.high, 4)) == (0.1871, 0.8129)
    assert p.rate == 0.5


def test_large_n_zero_is_rule_of_three_two_sided() -> None:
    assert clopper_pearson(0, 2000).high == pytest.approx(3.689 / 2000, rel=1e-3)


@pytest.mark.parametrize(("k", "n"), [(-1, 10), (11, 10), (0, 0)])
def test_bad_counts_are_refused(k: int, n: int) -> None:
    with pytest.raises(DomainError):
        clopper_pearson(k, n)


def test_bad_confidence_is_refused() -> None:
    with pytest.raises(DomainError):
        clopper_pearson(1, 10, confidence=1.0)
