"""The router's ``access_control`` generated from the registry: deny by default, per-operator rules only.

Key space v2 puts the operator in every key (``docs/wire.md``)::

    utm/v2/<airspace>/state/<operator>/<vehicle_id>
    utm/v2/<airspace>/batch/<operator>/<fleet>
    utm/v2/<airspace>/alerts/<operator>/<ownship>/<obstacle>
    utm/v2/<airspace>/links/<operator>/<vehicle_id>
    utm/v2/<airspace>/truth/<operator>/<vehicle_id>

(and key space v3, the tiled inputs of the monitor workers, keeps the operator in the same place:
``utm/v3/<airspace>/state/<operator>/<region>/<tile>/<vehicle_id>``, granted as ``utm/v3/*/state/<op>/**``;
the service may also declare and watch the workers' liveliness tokens ``utm/v3/*/workers/*``)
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

**Open conflicts across reconnects** (issue 15, ``docs/deployment.md``): the
service publishes alerts with Zenoh's advanced publisher (a cache, a
liveliness token and a queryable under ``<key>/@adv/pub/...``) and readers
subscribe with the advanced subscriber (history queries and liveliness
subscriptions under ``<their key expression>/@adv/**``).  ``@adv`` is a
verbatim chunk that no ``*``/``**`` matches, so these get rules of their own,
within the same per-operator key expressions: whoever may receive a key may
query its publishers' caches and be told of their tokens, and only the
service may answer (``reply``) on alert keys.

**Router meshes**: the routers' certificates (every ``router`` identity in
force, each router's own, plus ``routers``: the shared certificate of a bus
that does not record it) get one subject that may exchange everything on
``utm/v2/**`` and ``utm/v3/**`` (and their ``@adv`` keys) in both
directions, so a router forwards to and from the other routers of the mesh,
and the routers' probes of each other on ``@utm/probe/**``
(:mod:`utm.transport.probe`), which no client may touch; the client rules
above still apply at each router's edge.  A revoked router credential leaves
the subject at the next reload: the other routers then deny everything it
forwards, and it theirs (and it exits, ``utm.bus.router``).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Final

from utm.transport.probe import PROBE_KEYS
from utm.wire import keys

__all__ = [
    "KEY_ROOT",
    "KEY_ROOT_V3",
    "Identity",
    "access_control",
    "fingerprint",
]

KEY_ROOT: Final = f"{keys.PREFIX}/{keys.VERSION}"
"""The versioned key space the rules are written for (``utm.wire.keys``, v2: the operator in every key)."""

_ALL: Final = f"{KEY_ROOT}/**"
KEY_ROOT_V3: Final = f"{keys.PREFIX}/{keys.V3}"
"""The tiled input keys and worker tokens (``utm.wire.keys`` v3, opt-in monitor workers): the operator is kept
in the same place, so the same per-operator rules cover them."""
_ALL3: Final = f"{KEY_ROOT_V3}/**"
_EVERYTHING: Final = (_ALL, _ALL3)
_WORKERS: Final = f"{KEY_ROOT_V3}/*/{keys.WORKERS}/*"
ADV: Final = "@adv"
"""The verbatim chunk under which ``zenoh.ext`` advanced publishers/subscribers declare their tokens and caches."""

_FORWARDED: Final = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
"""Every message kind Zenoh's ACL knows: what one router of the mesh exchanges with another."""


def _adv(key_exprs: Sequence[str]) -> list[str]:
    """The advanced pub/sub keys under each key expression (``.../@adv/**``)."""
    return [f"{k}/{ADV}/**" for k in key_exprs]


@dataclass(frozen=True, order=True)
class Identity:
    """One credential in force: the certificate's common name, its role and (for some roles) its operator."""

    common_name: str
    role: str
    operator_id: str | None = None


def _k(kind: str, operator: str, *rest: str) -> str:
    """``utm/v2/*/<kind>/<operator>/...``: every airspace, one operator (or ``*``), never a vehicle."""
    return "/".join((KEY_ROOT, "*", kind, operator, *rest))


def _k3(kind: str, operator: str) -> str:
    """``utm/v3/*/<kind>/<operator>/**``: every airspace, region and tile of one operator's inputs."""
    return "/".join((KEY_ROOT_V3, "*", kind, operator, "**"))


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
        inputs = [_k(keys.STATE, operator, "*"), _k(keys.BATCH, operator, "*")]
        return [*inputs, _k3(keys.STATE, operator), _k3(keys.BATCH, operator)], [
            _k(keys.ALERTS, operator, "**"),
            _k(keys.LINKS, operator, "**"),
        ]
    if role == "dashboard" and operator is not None:
        return [], [_k(keys.ALERTS, operator, "**"), _k(keys.LINKS, operator, "**")]
    if role == "simulator" and operator is not None:
        if not simulation:
            return [], []
        puts = [_k(keys.TRUTH, operator, "*"), _k(keys.STATE, operator, "*"), _k(keys.BATCH, operator, "*")]
        return [*puts, _k3(keys.STATE, operator), _k3(keys.BATCH, operator)], []
    if role == "service":
        return [_k(keys.ALERTS, "*", "*", "*"), _k(keys.LINKS, "*", "*")], list(_EVERYTHING)
    if role in ("auditor", "recorder"):
        return [], list(_EVERYTHING)
    return [], []


def _cached_alerts(role: str) -> list[str]:
    """Alert keys whose advanced publishers (caches) ``role`` may declare: the service's alerts."""
    return [_k(keys.ALERTS, "*", "*", "*")] if role == "service" else []


def access_control(identities: Iterable[Identity], *, simulation: bool, routers: Iterable[str] = ()) -> dict[str, Any]:
    """The ``access_control`` section of a router's configuration (Zenoh 1.x), deny by default.

    One subject per (role, operator) listing the common names in force, and
    the rules that subject needs; a (role, operator) with no credential in
    force gets no subject (and so nothing).  The result is deterministic:
    the same identities give the same JSON (:func:`fingerprint`).
    ``routers`` are common names of router certificates to add to the ``router`` identities (the shared
    certificate of a bus that does not record it, :func:`utm.bus.deployment.mesh_common_names`).
    """
    groups: dict[tuple[str, str | None], set[str]] = {}
    mesh = set(routers)
    for ident in identities:
        if ident.role == "router":
            mesh.add(ident.common_name)
        else:
            groups.setdefault((ident.role, ident.operator_id), set()).add(ident.common_name)
    rules: list[dict[str, Any]] = [_rule("told-of-subscribers", ["declare_subscriber"], "egress", list(_EVERYTHING))]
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
            # Advanced subscriber: query the caches, be told of publishers' tokens, get replies and heartbeats.
            history_in = ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]
            rules.append(_rule(f"{sid}.history", history_in, "ingress", _adv(reads)))
            rules.append(_rule(f"{sid}.recover", ["reply", "put", "liveliness_token"], "egress", reads + _adv(reads)))
            mine += [f"{sid}.subscribe", f"{sid}.receive", f"{sid}.history", f"{sid}.recover"]
        cached = _cached_alerts(role)
        if cached:
            # Advanced publisher: its cache (a queryable), its token, its heartbeats, and the replies it sends.
            rules.append(
                _rule(f"{sid}.cache", ["declare_queryable", "liveliness_token", "put"], "ingress", _adv(cached))
            )
            rules.append(_rule(f"{sid}.answer", ["reply"], "ingress", cached + _adv(cached)))
            rules.append(_rule(f"{sid}.asked", ["query"], "egress", _adv([_k(keys.ALERTS, "*", "**")])))
            mine += [f"{sid}.cache", f"{sid}.answer", f"{sid}.asked"]
        if role == "service":
            # monitor workers (utm monitor --worker): their liveliness tokens, who is alive, and the answers
            live = ["liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]
            rules.append(_rule(f"{sid}.workers", live, "ingress", [_WORKERS]))
            rules.append(_rule(f"{sid}.workers-seen", ["liveliness_token", "reply"], "egress", [_WORKERS]))
            mine += [f"{sid}.workers", f"{sid}.workers-seen"]
        subjects.append({"id": sid, "cert_common_names": sorted(names)})
        policies.append({"id": sid, "rules": mine, "subjects": [sid]})
    if mesh:
        forward = [*_EVERYTHING, *_adv([_ALL]), PROBE_KEYS]  # and the routers' probes of each other
        rules.append(_rule("router.forward-in", _FORWARDED, "ingress", forward))
        rules.append(_rule("router.forward-out", _FORWARDED, "egress", forward))
        subjects.append({"id": "router", "cert_common_names": sorted(mesh)})
        policies.append({"id": "router", "rules": ["router.forward-in", "router.forward-out"], "subjects": ["router"]})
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
