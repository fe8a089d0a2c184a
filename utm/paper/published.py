"""Every safety radius the paper reports, with the inputs it prints.

Source: Quan, Fu, Cai, IEEE T-ITS 2022, Section IV (Table I, the cooperative
simulation and the three flight experiments).  ``paper`` is the printed value
(two decimals); :func:`reproduce` recomputes each from Theorem 2.
"""

from __future__ import annotations

from dataclasses import dataclass

from utm.core import RadiusInputs, certify

__all__ = ["PUBLISHED", "PublishedRadius", "Reproduced", "reproduce"]


@dataclass(frozen=True)
class PublishedRadius:
    name: str
    section: str
    inputs: RadiusInputs
    paper: float
    note: str = ""


def _table_i(b: float, b_o: float, v_b: float, v_bo: float, tau: float, theta: float) -> RadiusInputs:
    # IV.A.1: r_m = 5, l = 5, v_m = 10, r_o = 10, obstacle at constant 5 m/s (v_o = 5), T_s = 0.01.
    return RadiusInputs(
        r_m=5, l=5, v_m=10, b=b, v_b=v_b, r_o=10, v_o=5, b_o=b_o, v_bo=v_bo, T_s=0.01, tau_dm=tau, theta_m=theta
    )


_EXPERIMENT = dict(r_m=0.2, l=2, v_m=0.1, T_s=0.01)

PUBLISHED: tuple[PublishedRadius, ...] = (
    PublishedRadius("Table I case A", "IV.A.1", _table_i(0, 0, 0, 0, 0, 0.0), 5.30),
    PublishedRadius("Table I case B", "IV.A.1", _table_i(3, 1, 3, 1, 1, 0.10), 14.30),
    PublishedRadius("Table I case C", "IV.A.1", _table_i(5, 2, 6, 5, 2, 0.20), 22.31),
    PublishedRadius(
        "Cooperative simulation",
        "IV.A.3",
        RadiusInputs(r_m=5, l=5, v_m=5, b=3, v_b=3, r_o=10, v_o=5, b_o=1, v_bo=1, T_s=0.01, tau_dm=1, theta_m=0.10),
        14.14,
        "v_m = 5 and the fastest obstacle v_o,3 = 5 m/s; Case B link.",
    ),
    PublishedRadius(
        "Flight experiment 1",
        "IV.B.1",
        RadiusInputs(**_EXPERIMENT, b=0.10, v_b=0.08, r_o=0.2, v_o=0.1, b_o=0.03, v_bo=0.01, tau_dm=1, theta_m=0.10),
        0.47,
        "The obstacle hovers and the paper prints no v_o. With v_o = v_m = 0.1 (as in experiments 2 and 3) "
        "the formula gives 0.44, but then condition (iii) fails, while the paper says it holds; condition (iii) "
        "needs v_o <= 0.01, which gives 0.33-0.34. Only v_o of about 0.12-0.13 m/s, printed nowhere, gives "
        "0.47: most likely the radius was computed with other inputs than those printed.",
    ),
    PublishedRadius(
        "Flight experiment 2",
        "IV.B.2",
        RadiusInputs(**_EXPERIMENT, b=0.2, v_b=0.08, r_o=0.2, v_o=0.1, b_o=0.1, v_bo=0.01, tau_dm=2, theta_m=0.30),
        0.71,
    ),
    PublishedRadius(
        "Flight experiment 3",
        "IV.B.3",
        RadiusInputs(
            **_EXPERIMENT, b=0.012, v_b=0.012, r_o=0.23, v_o=0.1, b_o=0.01, v_bo=0.01, tau_dm=0.1, theta_m=0.01
        ),
        0.23,
        "The formula gives 0.2435, which rounds to 0.24, not 0.23. Dropping one of its two 0.01 m terms "
        "(v_o tau_dm = 0.1 x 0.1, or b_o) gives 0.2335, which rounds to 0.23; the printed inputs cannot tell "
        "which. The other explanation is that r_s was copied from the printed r_o (also 0.23). The dropped term "
        "is the more plausible: it reproduces the printed value from the printed inputs by one slip in the "
        "sum, while the copy needs r_s to equal r_o by accident.",
    ),
)


@dataclass(frozen=True)
class Reproduced:
    published: PublishedRadius
    computed: float
    condition_iii: bool

    @property
    def matches(self) -> bool:
        """Equal to the paper's two-decimal rounding."""
        return round(self.computed, 2) == self.published.paper


def reproduce() -> list[Reproduced]:
    """Recompute every published radius with Theorem 2."""
    out = []
    for item in PUBLISHED:
        result = certify(item.inputs)
        out.append(Reproduced(item, float(result.r_s), bool(result.condition_iii)))
    return out
