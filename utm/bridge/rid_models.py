"""msgspec twins of ``uas_standards``' F3411 models, derived from them at import (not written by hand).

Why: ``ImplicitDict.parse`` resolves the type hints of every class on every
call (``typing.get_type_hints``), about 1 ms per ``RIDAircraftState`` on this
machine, and it coerces with ``float(value)``, so ``true`` and ``"5"`` pass
as numbers.  :func:`twin` reads the same type hints and defaults once and
builds a ``msgspec.Struct`` per class: the field names, types, enums (the
library's own ``Enum`` classes), required fields and defaults are the
library's; decoding is msgspec's, strict on JSON types.
``tests/bridge/test_rid_models.py`` checks on real and mutated states that
whatever a twin accepts, ``ImplicitDict.parse`` accepts with the same
values.

Mapping of the hints: an ``ImplicitDict`` subclass -> its twin; ``Enum`` ->
itself; ``StringBasedDateTime`` -> ``str`` (the caller reads it with
``datetime.fromisoformat``); ``float``/``int``/``bool``/``str``/``dict`` ->
themselves; ``X | None``, ``list[X]`` -> the same of the twins.  A field with
a class default keeps it; an optional field without one defaults to
``None`` (ImplicitDict leaves it absent; both read as "not reported"); any
other field is required.  Unknown fields are ignored, as ImplicitDict
keeps but never reads them.
"""

from __future__ import annotations

import types
import typing
from enum import Enum
from typing import Any, Final

import msgspec
from implicitdict import ImplicitDict, StringBasedDateTime
from uas_standards.astm.f3411.v22a import api as f3411
from uas_standards.interuss.automated_testing.rid.v1 import injection

__all__ = ["F3411State", "InjectionState", "twin"]

_TWINS: dict[type, type[msgspec.Struct]] = {}
_PLAIN: Final = (float, int, bool, str, dict)


def _hint(tp: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        return typing.Union[tuple(_hint(a) for a in typing.get_args(tp))]  # noqa: UP007  # built at run time
    if origin is list:
        (item,) = typing.get_args(tp)
        return list[_hint(item)]  # type: ignore[misc]
    if tp is type(None):
        return tp
    if isinstance(tp, type):
        if issubclass(tp, StringBasedDateTime):
            return str
        if issubclass(tp, ImplicitDict):
            return twin(tp)
        if issubclass(tp, Enum) or tp in _PLAIN:
            return tp
    raise TypeError(f"no msgspec twin for the hint {tp!r}")


def twin(cls: type[ImplicitDict]) -> type[msgspec.Struct]:
    """The ``msgspec.Struct`` twin of an ``ImplicitDict`` model class (cached)."""
    found = _TWINS.get(cls)
    if found is not None:
        return found
    hints = typing.get_type_hints(cls)
    fields: list[tuple[str, Any, Any]] = []
    for name, tp in hints.items():
        hint = _hint(tp)
        if name in cls.__dict__:
            default = cls.__dict__[name]
        elif type(None) in typing.get_args(tp):
            default = None
        else:
            default = msgspec.NODEFAULT
        fields.append((name, hint, default))
    struct = msgspec.defstruct(
        f"{cls.__name__}Twin", fields, kw_only=True, module=__name__, frozen=True, omit_defaults=True
    )
    _TWINS[cls] = struct
    return struct


F3411State: Final = twin(f3411.RIDAircraftState)
"""F3411-22a ``RIDAircraftState`` (``GET /uss/flights``)."""
InjectionState: Final = twin(injection.RIDAircraftState)
"""The InterUSS injection API's ``RIDAircraftState`` (flight records, test injections)."""
