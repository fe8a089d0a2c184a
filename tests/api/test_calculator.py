"""Coalesced radius requests: one core call for many, each answer bit for bit the scalar one."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from utm.api.calculator import BatchedCalculator, PairResult
from utm.core import RadiusInputs, certify, certify_held_age, n_max_for_risk
from utm.errors import DomainError
from utm.registry.radius_policy import DEFAULT_CHOICE, FORMULA_1_CHOICE

BASE = RadiusInputs(
    r_m=5.0, l=5.0, v_m=10.0, b=3.0, v_b=3.0, r_o=10.0, v_o=5.0, b_o=1.0, v_bo=1.0, T_s=0.01, tau_dm=1.0, theta_m=0.1
)


def _varied(k: int) -> RadiusInputs:
    rng = np.random.default_rng(k)
    return dataclasses.replace(
        BASE, b=float(rng.uniform(0, 5)), tau_dm=float(rng.uniform(0, 2)), theta_m=float(rng.uniform(0, 0.5))
    )


def test_concurrent_requests_share_one_core_call_and_match_the_scalar_call() -> None:
    calc = BatchedCalculator()
    inputs = [_varied(k) for k in range(40)]

    async def run() -> list[object]:
        return list(await asyncio.gather(*(calc.certify(x, FORMULA_1_CHOICE) for x in inputs)))

    results = asyncio.run(run())
    assert calc.batches == 1
    for x, got in zip(inputs, results, strict=True):
        want = certify(x)
        assert (got.r_v, got.r_e, got.r_s, got.r_s_plus_r_o, got.speed_margin) == (  # type: ignore[attr-defined]
            float(want.r_v),
            float(want.r_e),
            float(want.r_s),
            float(want.r_s_plus_r_o),
            float(want.speed_margin),
        )
        assert got.condition_iii == bool(want.condition_iii)  # type: ignore[attr-defined]


def test_a_bad_input_fails_alone() -> None:
    calc = BatchedCalculator()
    bad = dataclasses.replace(BASE, theta_m=1.0)

    async def run() -> list[object]:
        return list(await asyncio.gather(*(calc.certify(x) for x in (BASE, bad, BASE)), return_exceptions=True))

    good1, error, good2 = asyncio.run(run())
    assert isinstance(error, DomainError)
    assert error.field == "theta_m"
    assert good1 == good2
    assert good1.r_s == float(certify_held_age(BASE, 11).r_s)  # type: ignore[attr-defined]


def test_formula_2_requests_share_a_core_call_and_match_the_scalar_call() -> None:
    calc = BatchedCalculator()
    inputs = [_varied(k) for k in range(40)]

    async def run() -> list[PairResult]:
        mixed = [calc.certify(x, FORMULA_1_CHOICE if k % 2 else DEFAULT_CHOICE) for k, x in enumerate(inputs)]
        return list(await asyncio.gather(*mixed))

    results = asyncio.run(run())
    assert calc.batches == 2  # one core call per formula choice
    for k, (x, got) in enumerate(zip(inputs, results, strict=True)):
        if k % 2:
            assert got.r_s == float(certify(x).r_s) and got.n_max is None
            continue
        n, p = n_max_for_risk(float(x.theta_m), float(x.T_s), 1e-6)  # type: ignore[arg-type]
        want = certify_held_age(x, n)
        assert (got.r_v, got.r_e, got.r_s, got.age_bound) == (
            float(want.r_v),
            float(want.r_e),
            float(want.r_s),
            float(want.age_bound),
        )
        assert (got.n_max, got.run_probability) == (n, p)


def test_batches_are_capped() -> None:
    calc = BatchedCalculator(max_batch=8)

    async def run() -> None:
        await asyncio.gather(*(calc.certify(BASE) for _ in range(20)))

    asyncio.run(run())
    assert calc.batches == 3


@pytest.mark.parametrize("n", [1, 2])
def test_sequential_requests_are_not_held_back(n: int) -> None:
    calc = BatchedCalculator()

    async def run() -> None:
        for _ in range(n):
            await asyncio.wait_for(calc.certify(BASE), timeout=1.0)

    asyncio.run(run())
    assert calc.batches == n
