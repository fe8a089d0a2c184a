"""Scenario files: every packaged file loads, radii come from utm.core, bad files are refused clearly."""

import dataclasses
import tomllib

import numpy as np
import pytest

from sim_agents.engine import Engine
from sim_agents.link import Packets
from sim_agents.radii import RadiusTable
from sim_agents.scenario import available_scenarios, load_scenario, parse_scenario, random_swarm, scenario_cases
from utm.core import FORMULA2_NAME, certify_held_age, n_max_for_risk
from utm.errors import DomainError

PAPER = ["paper_cooperative", "paper_one_obstacle", "paper_three_obstacles"]


def test_the_paper_scenarios_are_packaged():
    assert set(PAPER) <= set(available_scenarios())
    assert scenario_cases("paper_one_obstacle") == ["A", "B", "C"]
    assert scenario_cases("paper_cooperative") == []


@pytest.mark.parametrize("name", PAPER)
def test_every_case_of_every_file_loads(name):
    for case in scenario_cases(name) or [None]:
        spec = load_scenario(name, case=case)
        assert spec.case == case and spec.n_steps > 0
        RadiusTable(spec)  # every pair certifiable


@pytest.mark.parametrize(("case", "paper"), [("A", 5.30), ("B", 14.30), ("C", 22.31)])
def test_one_obstacle_radius_is_table_i(case, paper):
    spec = load_scenario("paper_one_obstacle", case=case)
    table = RadiusTable(spec)
    uav, obstacle = spec.index("uav"), spec.index("obstacle")
    assert round(float(table.r_s(np.array([uav]), np.array([obstacle]))[0]), 2) == paper


def test_formula_2_radii_are_the_registrys():
    """A scenario flown by formula 2 avoids with the radius the registry certifies (Theorem B's premise)."""
    spec = dataclasses.replace(load_scenario("paper_one_obstacle", case="B"), radius_formula=FORMULA2_NAME)
    table = RadiusTable(spec)
    uav, obstacle = np.array([spec.index("uav")]), np.array([spec.index("obstacle")])
    inputs = table.fleet.inputs(uav, obstacle)
    n, _ = n_max_for_risk(0.1, 0.01, 1e-6)
    assert float(table.r_s(uav, obstacle)[0]) == float(certify_held_age(inputs, n).r_s[0])
    assert round(float(table.r_s(uav, obstacle)[0]), 2) == 16.02  # docs/formula2.md, section 7
    assert table.max_r_s_plus_r_o() >= float(table.r_s_plus_r_o(uav, obstacle)[0])
    doc = tomllib.loads('radius_formula = "utm/held-age-bound"\nrisk_per_hour = 1e-9\n')
    spec9 = parse_scenario({**_doc(), **doc})
    assert (spec9.radius_formula, spec9.risk_per_hour) == (FORMULA2_NAME, 1e-9)


def test_three_obstacles_use_one_radius_the_largest():
    spec = load_scenario("paper_three_obstacles", case="B")
    table = RadiusTable(spec)
    obs = np.array([spec.index(f"obstacle-{i}") for i in (1, 2, 3)])
    r_s = table.r_s(np.full(3, spec.index("uav")), obs)
    assert np.all(np.round(r_s, 2) == 14.30)  # v_o = 5, the fastest, for all three (Theorem 4)


def test_cooperative_radius_is_14_14():
    spec = load_scenario("paper_cooperative")
    table = RadiusTable(spec)
    obs = np.array([spec.index(f"coop-{i}") for i in (1, 2, 3)])
    assert np.all(np.round(table.r_s(np.full(3, spec.index("uav")), obs), 2) == 14.14)


def test_case_overrides_kind_defaults_and_vehicle_fields():
    spec = load_scenario("paper_one_obstacle", case="C")
    uav = spec.vehicles[spec.index("uav")]
    assert (uav.noise.model, uav.noise.b, uav.noise.v_b) == ("rotating", 5.0, 6.0)
    assert (uav.link.T_s, uav.link.tau_d, uav.link.theta) == (0.01, 2.0, 0.2)
    assert load_scenario("paper_one_obstacle").case == "B"  # default_case


_GE = {"loss": "gilbert-elliott", "p_gb": 0.05, "p_bg": 0.3, "loss_good": 0.02, "loss_bad": 0.8}


def _uav(link, id="a"):
    return {"id": id, "kind": "uav", "p0": [0, 0, 0], "link": link}


def _doc(**changes):
    base = {
        "name": "t",
        "step": 0.1,
        "duration": 1.0,
        "vehicles": [{"id": "a", "kind": "uav", "p0": [0, 0, 0]}, {"id": "b", "kind": "obstacle", "p0": [50, 0, 0]}],
    }
    base.update(changes)
    return base


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        (_doc(speed=3), "<scenario>"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "colour": "red"}]), "vehicles[0]"),
        (_doc(vehicles=[{"id": "a", "kind": "boat", "p0": [0, 0, 0]}]), "a.kind"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0]}]), "vehicles[0].p0"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "radius": -1}]), "a.radius"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "l": 0}]), "a.l"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "v0": [20, 0, 0], "v_m": 10}]), "a.v0"),
        (
            _doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0]}, {"id": "a", "kind": "uav", "p0": [1, 0, 0]}]),
            "vehicles",
        ),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "link": {"theta": 1.5}}]), "link.theta"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "link": {"T_s": 0.15}}]), "a.link.T_s"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "noise": {"model": "pink"}}]), "noise.model"),
        (_doc(duration=1.05), "duration"),
        (_doc(controller={"band": -1.0}), "band"),
        (_doc(radius_policy="max"), "radius_policy"),
        (_doc(radius_formula="theorem-9"), "radius_formula"),
        (_doc(radius_formula="utm/held-age-bound", risk_per_hour=1.0), "risk_per_hour"),
        (_doc(cases={"X": {}}), "case"),
        (_doc(cases={"X": {"vehicle": {"zz": {"v_m": 3}}}}, default_case="X"), "cases.X.vehicle"),
        (_doc(vehicles=[]), "vehicles"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "link": {"jitter": -0.1}}]), "link.jitter"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "link": {"loss": "pink"}}]), "link.loss"),
        (_doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "link": {"p_gb": 0.1}}]), "link.p_gb"),
        (
            _doc(vehicles=[{"id": "a", "kind": "uav", "p0": [0, 0, 0], "link": {"theta": "0.1"}}]),
            "vehicles[0].link.theta",
        ),
        (
            _doc(vehicles=[_uav({"loss": "gilbert-elliott", "p_gb": 0.1, "p_bg": 0.2, "loss_good": 0.0})]),
            "link.loss_bad",
        ),
        (_doc(vehicles=[_uav({**_GE, "loss_bad": 1.5})]), "link.loss_bad"),
        (_doc(vehicles=[_uav({**_GE, "theta": 0.1})]), "link.theta"),
        (_doc(vehicles=[_uav({**_GE, "p_gb": 0.0, "p_bg": 0.0})]), "link.p_bg"),
    ],
)
def test_bad_scenarios_are_refused_naming_the_field(doc, field):
    with pytest.raises(DomainError) as err:
        parse_scenario(doc)
    assert err.value.field == field


def test_unknown_case_and_unknown_file():
    with pytest.raises(DomainError, match="no case 'D'"):
        load_scenario("paper_one_obstacle", case="D")
    with pytest.raises(DomainError, match="neither"):
        load_scenario("no_such_scenario")


def test_a_file_on_disk_loads(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(
        'name = "mine"\nstep = 0.05\nduration = 2.0\n[[vehicles]]\nid = "x"\nkind = "uav"\np0 = [0, 0, 10]\n'
    )
    spec = load_scenario(path)
    assert spec.name == "mine" and spec.n_steps == 40
    with open(path, "rb") as fh:
        assert tomllib.load(fh)["name"] == "mine"


def test_random_swarm_is_seeded_and_inside_its_box():
    box = ((0.0, 1000.0), (-500.0, 500.0), (50.0, 120.0))
    one, two, other = random_swarm(500, box, 7), random_swarm(500, box, 7), random_swarm(500, box, 8)
    assert one == two and one != other
    p0 = np.array([v.p0 for v in one.vehicles])
    goals = np.array([v.target for v in one.vehicles])
    lo, hi = np.array(box)[:, 0], np.array(box)[:, 1]
    assert np.all((p0 >= lo) & (p0 <= hi)) and np.all((goals >= lo) & (goals <= hi))
    assert len({v.id for v in one.vehicles}) == 500
    assert {v.fleet for v in random_swarm(2500, box, 1, fleet_size=1000).vehicles} == {
        "fleet-0000",
        "fleet-0001",
        "fleet-0002",
    }
    with pytest.raises(DomainError):
        random_swarm(0, box, 1)


def test_jitter_and_a_gilbert_elliott_link_in_a_file_fly():
    doc = _doc(
        step=0.01,
        duration=5.0,
        vehicles=[
            _uav({"tau_d": 0.05, "jitter": 0.073, "T_s": 0.03}),
            {"id": "b", "kind": "obstacle", "p0": [50, 0, 0], "motion": "constant_velocity", "link": _GE},
        ],
    )
    spec = parse_scenario(doc)
    a, b = spec.vehicles
    assert a.link.declared_tau_dm == pytest.approx(0.123)  # the transport-delay bound: tau_d + jitter
    assert a.link.declared_theta_m == 0.0 and a.link.loss == "bernoulli"
    assert b.link.declared_theta_m == 0.8  # max(loss_good, loss_bad): a valid i.i.d. bound
    assert b.link.mean_loss == pytest.approx((0.05 * 0.8 + 0.3 * 0.02) / 0.35)
    engine = Engine(spec)
    assert engine.link.jitter_ns.tolist() == [73_000_000, 0]
    sent, prev = [], engine.link.held_seq.copy()
    for out in engine.stream():
        sent.append(out.sent)
        assert np.all(engine.link.held_seq >= prev)
        prev = engine.link.held_seq.copy()
    log = Packets.concatenate(sent)
    d = (log.arrival_ns - log.send_ns)[log.sender == 0]
    assert d.min() >= 50_000_000 and d.max() <= 123_000_000 and d.max() - d.min() > 60_000_000
    lost_b = log.lost[log.sender == 1]
    assert 0 < lost_b.mean() < 0.5 and engine.link.run_max[1] >= 2
    assert not log.lost[log.sender == 0].any()
    # Same spec, same seed: the same flight.
    again = Packets.concatenate([out.sent for out in Engine(spec).stream()])
    assert again.to_bytes() == log.to_bytes()
