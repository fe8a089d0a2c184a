"""``utm bus``: a deployment's bus security: its CA, the credentials utm issues, the router's ACL.

::

    utm bus init DIR --host router.example --host 10.0.0.5   # CA, router certificate (SANs), service credential
    utm bus issue DIR --role operator --operator acme        # a client certificate, recorded in the registry
    utm bus issue DIR --role router --host router-2.example  # one router's own certificate (utm router --credential)
    utm bus revoke SERIAL|CN                                 # the router drops it at its next reload
    utm bus list                                             # what was issued, in force or not
    utm bus acl DIR                                          # the access_control the router would load now

Private keys are written only to files created 0600; the registry keeps
each certificate's public facts.  See ``docs/bus.md``.
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Annotated

import typer

from utm.errors import UtmError
from utm.settings import Settings

app = typer.Typer(help="Bus security: deployment CA, credentials (mutual TLS), router ACL.", no_args_is_help=True)

RegistryOption = Annotated[
    str | None,
    typer.Option("--registry", help="Registry URL; default: UTM_DATABASE_URL or the SQLite file in UTM_DATA_DIR."),
]


def _url(registry: str | None) -> str:
    return registry or Settings().resolved_database_url()


def _fail(exc: Exception) -> typer.Exit:
    typer.echo(f"error: {exc}", err=True)
    return typer.Exit(2)


@app.command("init")
def init(
    directory: Annotated[Path, typer.Argument(help="New bus directory (holds the CA's private key).")],
    host: Annotated[list[str], typer.Option("--host", help="Router host name or IP address (repeatable).")],
    simulation: Annotated[
        bool, typer.Option(help="A simulation deployment: simulator credentials and truth keys exist.")
    ] = False,
    name: Annotated[str, typer.Option(help="Deployment name (in the CA's subject).")] = "utm",
    service_days: Annotated[float, typer.Option(min=0.001, help="Validity of the service credential.")] = 90.0,
    registry: RegistryOption = None,
) -> None:
    """Create the CA, the shared router certificate and a service credential; record both."""
    from utm.bus.deployment import init_bus, issue_credential, record_shared_router
    from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head

    target = _url(registry)
    try:
        upgrade_to_head(target)
        bus = init_bus(directory, hosts=host, simulation=simulation, name=name)
        engine = create_engine_for(target)
        try:
            with unit_of_work(session_factory(engine)) as s:
                record_shared_router(bus, s)
                cred = issue_credential(bus, s, role="service", days=service_days, label="utm bus init")
        finally:
            engine.dispose()
    except (UtmError, ValueError) as exc:
        raise _fail(exc) from None
    typer.echo(f"bus CA and router certificate in {directory} (router hosts: {', '.join(host)})")
    typer.echo(f"service credential {cred.common_name} in {cred.path} (UTM_BUS_CREDENTIAL for utm serve)")


@app.command("issue")
def issue(
    directory: Annotated[Path, typer.Argument(help="Bus directory (utm bus init).")],
    role: Annotated[
        str, typer.Option(help="operator, dashboard, simulator, service, auditor, recorder or router.")
    ] = "operator",
    operator: Annotated[
        str | None, typer.Option(help="The operator it acts for (operator/dashboard/simulator).")
    ] = None,
    days: Annotated[float | None, typer.Option(help="Validity in days (default per role: operator 7).")] = None,
    out: Annotated[Path | None, typer.Option(help="Write the credential here (default DIR/credentials/<CN>).")] = None,
    label: Annotated[str, typer.Option(help="What the credential is for.")] = "",
    host: Annotated[
        list[str] | None,
        typer.Option("--host", help="A router credential's host name or IP address (repeatable; role router only)."),
    ] = None,
    registry: RegistryOption = None,
) -> None:
    """Issue a client certificate (a router's: server and client, for --host) and record it in the registry."""
    from utm.bus.deployment import BusDir, issue_credential
    from utm.registry.db import create_engine_for, session_factory, unit_of_work, upgrade_to_head

    target = _url(registry)
    try:
        bus = BusDir.open(directory)
        upgrade_to_head(target)
        engine = create_engine_for(target)
        try:
            with unit_of_work(session_factory(engine)) as s:
                cred = issue_credential(
                    bus, s, role=role, operator_id=operator, days=days, out=out, label=label, hosts=host or ()
                )
        finally:
            engine.dispose()
    except (UtmError, ValueError) as exc:
        raise _fail(exc) from None
    typer.echo(
        f"issued {cred.role} credential {cred.common_name} (serial {cred.serial}), valid until "
        f"{cred.not_after.isoformat()}",
        err=True,
    )
    typer.echo(str(cred.path))


@app.command("revoke")
def revoke(
    ident: Annotated[str, typer.Argument(help="Serial (hex) or common name of the credential.")],
    registry: RegistryOption = None,
) -> None:
    """Revoke a credential from now on; every router drops it at its next reload."""
    from utm.registry.bus_credentials import revoke_credential
    from utm.registry.db import create_engine_for, session_factory, unit_of_work

    engine = create_engine_for(_url(registry))
    try:
        with unit_of_work(session_factory(engine)) as s:
            row = revoke_credential(s, ident)
            name = row.common_name
    except UtmError as exc:
        raise _fail(exc) from None
    finally:
        engine.dispose()
    typer.echo(f"revoked {name}; routers drop it at their next registry check (utm router --reload-s)")


@app.command("list")
def list_(
    registry: RegistryOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="One JSON object per line.")] = False,
) -> None:
    """Every credential issued: serial, common name, role, operator, validity, and whether it is in force."""
    from utm.registry.bus_credentials import list_credentials
    from utm.registry.db import create_engine_for, session_factory

    engine = create_engine_for(_url(registry))
    now = dt.datetime.now(dt.UTC)
    try:
        with session_factory(engine)() as s:
            for c in list_credentials(s):
                if c.revoked_at is not None and c.revoked_at <= now:
                    state = f"revoked {c.revoked_at.isoformat()}"
                elif c.not_after <= now:
                    state = "expired"
                elif c.not_before > now:
                    state = "not yet valid"
                else:
                    state = "in force"
                if as_json:
                    typer.echo(
                        json.dumps(
                            {
                                "serial": c.serial,
                                "common_name": c.common_name,
                                "role": c.role,
                                "operator_id": c.operator_id,
                                "not_after": c.not_after.isoformat(),
                                "state": state,
                            }
                        )
                    )
                else:
                    typer.echo(
                        f"{c.serial}\t{c.common_name}\t{c.role}\t{c.operator_id or '-'}\t"
                        f"until {c.not_after.isoformat()}\t{state}"
                    )
    finally:
        engine.dispose()


@app.command("acl")
def acl(
    directory: Annotated[Path, typer.Argument(help="Bus directory (utm bus init).")],
    registry: RegistryOption = None,
) -> None:
    """Print the access_control section (JSON) a router of this bus would load now."""
    from utm.bus.acl import access_control
    from utm.bus.deployment import BusDir, identities_in_force, mesh_common_names
    from utm.registry.db import create_engine_for, session_factory

    try:
        bus = BusDir.open(directory)
    except UtmError as exc:
        raise _fail(exc) from None
    engine = create_engine_for(_url(registry))
    try:
        with session_factory(engine)() as s:
            section = access_control(
                identities_in_force(s), simulation=bus.simulation, routers=mesh_common_names(bus, s)
            )
    finally:
        engine.dispose()
    typer.echo(json.dumps(section, indent=2))
