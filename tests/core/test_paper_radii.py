"""The radii the paper publishes, recomputed from the inputs it prints."""

import pytest

from utm.core import RadiusInputs, certify


def table_i(b: float, b_o: float, v_b: float, v_bo: float, tau: float, theta: float) -> RadiusInputs:
    # Section IV.A.1: r_m = 5, l = 5, v_m = 10, r_o = 10, ||v_o|| = 5 (constant velocity), T_s = 0.01.
    return RadiusInputs(
        r_m=5, l=5, v_m=10, b=b, v_b=v_b, r_o=10, v_o=5, b_o=b_o, v_bo=v_bo, T_s=0.01, tau_dm=tau, theta_m=theta
    )


@pytest.mark.parametrize(
    ("case", "inputs", "paper"),
    [
        ("A", table_i(0, 0, 0, 0, 0, 0.0), 5.30),
        ("B", table_i(3, 1, 3, 1, 1, 0.10), 14.30),
        ("C", table_i(5, 2, 6, 5, 2, 0.20), 22.31),
        # Section IV.A.3, cooperative: v_m = 5 and the fastest obstacle v_o,3 = 5, Case B link.
        (
            "cooperative",
            RadiusInputs(r_m=5, l=5, v_m=5, b=3, v_b=3, r_o=10, v_o=5, b_o=1, v_bo=1, T_s=0.01, tau_dm=1, theta_m=0.10),
            14.14,
        ),
        # Section IV.B.2, flight experiment 2.
        (
            "experiment 2",
            RadiusInputs(
                r_m=0.2,
                l=2,
                v_m=0.1,
                b=0.2,
                v_b=0.08,
                r_o=0.2,
                v_o=0.1,
                b_o=0.1,
                v_bo=0.01,
                T_s=0.01,
                tau_dm=2,
                theta_m=0.30,
            ),
            0.71,
        ),
    ],
)
def test_published_radius_reproduces_to_rounding(case: str, inputs: RadiusInputs, paper: float) -> None:
    assert round(float(certify(inputs).r_s), 2) == paper, case


def test_condition_iii_matches_paper_cases() -> None:
    # Case B is built to satisfy v_m >= v_o + v_b + v_bo (10 >= 5+3+1), Case C not (10 < 5+6+5).
    assert bool(certify(table_i(3, 1, 3, 1, 1, 0.10)).condition_iii)
    assert not bool(certify(table_i(5, 2, 6, 5, 2, 0.20)).condition_iii)
    # The cooperative run violates it on purpose (v_m = v_o,3).
    coop = RadiusInputs(r_m=5, l=5, v_m=5, b=3, v_b=3, r_o=10, v_o=5, b_o=1, v_bo=1, T_s=0.01, tau_dm=1, theta_m=0.1)
    assert not bool(certify(coop).condition_iii)


def test_experiments_1_and_3_do_not_follow_from_the_formula() -> None:
    """Pin the formula's values; the paper prints 0.47 and 0.23 (docs/reproduction.md says why)."""
    exp1 = RadiusInputs(
        r_m=0.2, l=2, v_m=0.1, b=0.10, v_b=0.08, r_o=0.2, v_o=0.1, b_o=0.03, v_bo=0.01, T_s=0.01, tau_dm=1, theta_m=0.10
    )
    exp3 = RadiusInputs(
        r_m=0.2,
        l=2,
        v_m=0.1,
        b=0.012,
        v_b=0.012,
        r_o=0.23,
        v_o=0.1,
        b_o=0.01,
        v_bo=0.01,
        T_s=0.01,
        tau_dm=0.1,
        theta_m=0.01,
    )
    assert float(certify(exp1).r_s) == pytest.approx(0.44245, abs=5e-5)
    assert float(certify(exp3).r_s) == pytest.approx(0.24348, abs=5e-5)
    assert round(float(certify(exp1).r_s), 2) != 0.47
    assert round(float(certify(exp3).r_s), 2) != 0.23
