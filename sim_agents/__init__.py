"""Simulated agents that fly the paper's scenarios (Quan, Fu, Cai 2022, Section IV).

Pure simulation, no I/O: the VTOL model integrated exactly
(:mod:`~sim_agents.dynamics`), a Lemma 1 controller
(:mod:`~sim_agents.controller`), navigation noise (:mod:`~sim_agents.noise`),
the broadcast link (:mod:`~sim_agents.link`), scenarios as data
(:mod:`~sim_agents.scenario`) and the deterministic engine
(:mod:`~sim_agents.engine`).  :mod:`sim_agents.runner` (Zenoh publishing)
and :mod:`sim_agents.registration` (registry and REST API) are the only
modules here that do I/O; an import-linter contract keeps the rest pure.
"""

from sim_agents.controller import ControllerGains, command
from sim_agents.engine import Engine, StepOutput
from sim_agents.link import Packets
from sim_agents.result import PairLog, SimResult
from sim_agents.scenario import available_scenarios, load_scenario, random_swarm, scenario_cases
from sim_agents.spec import AirspaceSpec, LinkSpec, NoiseSpec, ScenarioSpec, VehicleSpec

__all__ = [
    "AirspaceSpec",
    "ControllerGains",
    "Engine",
    "LinkSpec",
    "NoiseSpec",
    "Packets",
    "PairLog",
    "ScenarioSpec",
    "SimResult",
    "StepOutput",
    "VehicleSpec",
    "available_scenarios",
    "command",
    "load_scenario",
    "random_swarm",
    "scenario_cases",
]
