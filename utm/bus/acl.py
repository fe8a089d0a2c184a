"""The router's ``access_control`` generated from the registry: deny by default, per-operator rules only.

Key space v2 puts the operator in every key (``docs/wire.md``)::

    utm/v2/<airspace>/state/<operator>/<vehicle_id>
    utm/v2/<airspace>/batch/<operator>/<fleet>
    utm/v2/<airspace>/alerts/<operator>/<ownship>/<obstacle>
    utm/v2/<airspace>/links/<operator>/<vehicle_id>
    utm/v2/<airspace>/truth/<operator>/<vehicle_id>

so a rule names an operator and never a vehicle: a new vehicle, a transfer
or a deletion changes no rule; a new credential, a revoked or expired one
changes the subjects (and the router reloads, :mod:`utm.bus.router`).

What each identity (subject = the client certificate's common name) may do:

==============  ==========================================================  =================================
role            put (ingress)                                               subscribe and receive
==============  ==========================================================  =================================
``operator``    ``state/<op>/*``, ``batch/<op>/*``                          ``alerts/<op>/**``, ``links/<op>/**``
``simulator``   ``truth/<op>/*``; in a simulation deployment also           nothing
                ``state/<op>/*``, ``batch/<op>/*``
``service``     ``alerts/*/*/*``, ``links/*/*``                             everything (``utm/v2/**``)
``auditor``,    nothing                                                     everything
``recorder``
``dashboard``   nothing                                                     ``alerts/<op>/**``, ``links/<op>/**``
==============  ==========================================================  =================================

Every identity may also *be told* of subscriptions (``declare_subscriber``
egress on ``utm/v2/**``): a Zenoh publisher sends nothing while it knows of
no matching subscriber, so without it no put would ever leave an allowed
publisher.  Anyone else (no certificate, a certificate utm did not record,
a revoked or expired one) matches no subject and gets the default: deny.
Truth keys exist only in a simulation deployment: elsewhere no simulator
credential can be issued, so no rule lets anyone put them.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Final

from utm.wire import keys

__all__ = [
    "KEY_ROOT",
    "Identity",
    "access_control",
    "fingerprint",
]

KEY_ROOT: Final = f"{keys.PREFIX}/{keys.VERSION}"
"""The versioned key space the rules are written for (``utm.wire.keys``, v2: the operator in every key)."""

_ALL: Final = f"{KEY_ROOT}/**"


@dataclass(frozen=True, order=True)
class Identity:
    """One credential in force: the certificate's common name, its role and (for some roles) its operator."""

    common_name: str
    role: str
    operator_id: str | None = None


def _k(kind: str, operator: str, *rest: str) -> str:
    """``utm/v2/*/<kind>/<operator>/...``: every airspace, one operator (or ``*``), never a vehicle."""
    return "/".join((KEY_ROOT, "*", kind, operator, *rest))


def _rule(rule_id: str, messages: Sequence[str], flow: str, key_exprs: Sequence[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": list(messages),
        "flows": [flow],
        "permission": "allow",
        "key_exprs": list(key_exprs),
    }


def _grants(role: str, operator: str | None, *, simulation: bool) -> tuple[list[str], list[str]]:
    """(key expressions it may put, key expressions it may subscribe to and receive) for one subject."""
    if role == "operator" and operator is not None:
        return [_k(keys.STATE, operator, "*"), _k(keys.BATCH, operator, "*")], [
            _k(keys.ALERTS, operator, "**"),
            _k(keys.LINKS, operator, "**"),
        ]
    if role == "dashboard" and operator is not None:
        return [], [_k(keys.ALERTS, operator, "**"), _k(keys.LINKS, operator, "**")]
    if role == "simulator" and operator is not None:
        if not simulation:
            return [], []
        return [_k(keys.TRUTH, operator, "*"), _k(keys.STATE, operator, "*"), _k(keys.BATCH, operator, "*")], []
    if role == "service":
        return [_k(keys.ALERTS, "*", "*", "*"), _k(keys.LINKS, "*", "*")], [_ALL]
    if role in ("auditor", "recorder"):
        return [], [_ALL]
    return [], []


def access_control(identities: Iterable[Identity], *, simulation: bool) -> dict[str, Any]:
    """The ``access_control`` section of a router's configuration (Zenoh 1.x), deny by default.

    One subject per (role, operator) listing the common names in force, and
    the rules that subject needs; a (role, operator) with no credential in
    force gets no subject (and so nothing).  The result is deterministic:
    the same identities give the same JSON (:func:`fingerprint`).
    """
    groups: dict[tuple[str, str | None], set[str]] = {}
    for ident in identities:
        groups.setdefault((ident.role, ident.operator_id), set()).add(ident.common_name)
    rules: list[dict[str, Any]] = [_rule("told-of-subscribers", ["declare_subscriber"], "egress", [_ALL])]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for (role, operator), names in sorted(groups.items(), key=lambda item: (item[0][0], item[0][1] or "")):
        sid = role if operator is None else f"{role}.{operator}"
        puts, reads = _grants(role, operator, simulation=simulation)
        mine = ["told-of-subscribers"]
        if puts:
            rules.append(_rule(f"{sid}.put", ["put"], "ingress", puts))
            mine.append(f"{sid}.put")
        if reads:
            rules.append(_rule(f"{sid}.subscribe", ["declare_subscriber"], "ingress", reads))
            rules.append(_rule(f"{sid}.receive", ["put"], "egress", reads))
            mine += [f"{sid}.subscribe", f"{sid}.receive"]
        subjects.append({"id": sid, "cert_common_names": sorted(names)})
        policies.append({"id": sid, "rules": mine, "subjects": [sid]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def fingerprint(acl: dict[str, Any]) -> str:
    """A short digest of an ``access_control`` section: the router reloads when it changes."""
    return hashlib.sha256(json.dumps(acl, sort_keys=True).encode()).hexdigest()[:16]
