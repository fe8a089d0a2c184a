"""ops/ stays true: the compose file, the systemd units and the Prometheus config name commands and options
that exist, routers that link to each other, clients that know every router, and targets that serve metrics.

No container or systemd runs here; every utm command line in ops/ is parsed by utm's own CLI (click's
parser, nothing invoked), so a renamed option or subcommand fails this test.
"""

from __future__ import annotations

import configparser
import json
import re
import shlex
from pathlib import Path
from typing import Any

import typer
import yaml

from utm.cli.main import app

OPS = Path(__file__).resolve().parents[2] / "ops"


def parse_utm(args: list[str]) -> dict[str, Any]:
    """Parse ``utm <args>`` down to the leaf command; its parameters (raises on an unknown option)."""
    cmd: Any = typer.main.get_command(app)  # typer's own (vendored) click classes
    parent = type(cmd).context_class(cmd, info_name="utm")
    name, rest = "utm", list(args)
    while hasattr(cmd, "get_command") and rest and not rest[0].startswith("-"):  # subcommands
        sub = cmd.get_command(parent, rest[0])
        assert sub is not None, f"no command {rest[0]!r} in {args}"
        name, rest, cmd = rest[0], rest[1:], sub
        parent = type(cmd).context_class(cmd, info_name=name, parent=parent)
    params = cmd.make_context(name, rest, parent=parent.parent).params
    return {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}


def compose() -> dict[str, Any]:
    return dict(yaml.safe_load((OPS / "compose" / "compose.yaml").read_text()))


def test_compose_runs_two_linked_routers_and_clients_of_both() -> None:
    services = compose()["services"]
    assert set(services) == {"postgres", "init", "router-1", "router-2", "monitor", "api", "prometheus"}
    routers = {name: parse_utm(services[name]["command"]) for name in ("router-1", "router-2")}
    for name, params in routers.items():
        other = "router-2" if name == "router-1" else "router-1"
        assert params["bus"] == Path("/bus") and params["listen"] == ["tls/0.0.0.0:7447"]
        assert params["connect"] == [f"tls/{other}:7447"], name  # the mesh link, over TLS
        assert params["credential"] == Path(f"/bus/{name}"), name  # its own credential
    # The router certificate names both routers (its SANs), so each router's TLS name checks out.
    init = services["init"]["command"][0]
    hosts = re.findall(r"--host (\S+)", init)
    assert {"router-1", "router-2"} <= set(hosts)
    commands = re.findall(r"\butm ([^&;]+)", init)
    assert [c.split()[:2] for c in commands] == [["db", "upgrade"], ["bus", "init"], ["bus", "issue"], ["bus", "issue"]]
    for command in commands:
        parse_utm(shlex.split(command))
    # ... and each router's own credential (role router) names that router, where the router reads it
    issued = {str(p["out"]): p for p in (parse_utm(shlex.split(c)) for c in commands[2:])}
    for name in ("router-1", "router-2"):
        assert issued[f"/bus/{name}"]["role"] == "router" and name in issued[f"/bus/{name}"]["host"], name
    for name in ("monitor", "api"):
        env = services[name]["environment"]
        assert json.loads(env["UTM_ZENOH_CONNECT"]) == ["tls/router-1:7447", "tls/router-2:7447"], name
        assert env["UTM_ZENOH_MODE"] == "client" and env["UTM_BUS_CREDENTIAL"] == "/bus/service"
        parse_utm(services[name]["command"])
    assert services["api"]["environment"]["UTM_MONITOR_ENABLED"] == "false"  # one evaluator: the monitor


def test_prometheus_scrapes_what_the_services_serve() -> None:
    services = compose()["services"]
    serves = {
        "api": str(parse_utm(services["api"]["command"])["port"]),
        "monitor": str(parse_utm(services["monitor"]["command"])["metrics_port"]),
    }
    conf = yaml.safe_load((OPS / "prometheus" / "prometheus.yml").read_text())
    targets = {t for job in conf["scrape_configs"] for sc in job["static_configs"] for t in sc["targets"]}
    assert targets == {f"{host}:{port}" for host, port in serves.items()}
    assert all(job["metrics_path"] == "/metrics" for job in conf["scrape_configs"])


def unit(name: str) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(interpolation=None, strict=False)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read_string((OPS / "systemd" / name).read_text().replace("\\\n", " "))
    return parser


def env_file(name: str) -> dict[str, str]:
    out = {}
    for line in (OPS / "systemd" / name).read_text().splitlines():
        if line and not line.startswith("#"):
            key, _, value = line.partition("=")
            out[key] = value
    return out


def exec_args(parser: configparser.ConfigParser, env: dict[str, str]) -> list[str]:
    """ExecStart as systemd runs it: ${VAR} one word, $VAR split on whitespace."""
    words = []
    for word in parser["Service"]["ExecStart"].split():
        if m := re.fullmatch(r"\$\{(\w+)\}", word):
            words.append(env[m[1]])
        elif m := re.fullmatch(r"\$(\w+)", word):
            words += env[m[1]].split()
        else:
            words.append(re.sub(r"%i", "1", word))
    assert words[0] == "/opt/utm/.venv/bin/utm"
    return words[1:]


def test_systemd_units_run_commands_that_exist_and_form_a_mesh() -> None:
    env = env_file("utm.env")
    assert json.loads(env["UTM_ZENOH_CONNECT"]) == ["tls/router-1.example:7447", "tls/router-2.example:7447"]
    for i, other in (("1", "2"), ("2", "1")):
        params = parse_utm(exec_args(unit("utm-router@.service"), env | env_file(f"router-{i}.env")))
        assert params["connect"] == [f"tls/router-{other}.example:7447"] and params["bus"] == Path("/etc/utm/bus")
        assert params["credential"] == Path("/etc/utm/bus/router-1")  # %i: each instance its own credential
    for name in ("utm-monitor.service", "utm-api.service", "utm-db-upgrade.service"):
        parse_utm(exec_args(unit(name), env))
    assert unit("utm-api.service")["Service"]["Environment"] == "UTM_MONITOR_ENABLED=false"
    for name in ("utm-router@.service", "utm-monitor.service", "utm-api.service"):
        assert unit(name)["Service"]["Restart"] == "always", name
