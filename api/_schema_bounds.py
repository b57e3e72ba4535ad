"""JSON Schema for the fields of sre's parameter dataclasses, with the bounds sre itself enforces.

sre validates its parameters in code (``Params.__post_init__``, ``GridSpec.__post_init__``,
``Mode.__post_init__``). So that the published schema says the same without a second copy of
those rules that could drift, each field's type comes from its annotation and its simple
bounds are found by asking the constructor: is 0 accepted, is a value just below it, is 90
accepted and just above it not, ... A rule between two fields (``r_min < r_max``, the grid's
cell count) cannot be written in JSON Schema; the server states it in its 422.

>>> from sre.params import Params
>>> field_schemas(lambda **kw: Params(**kw), Params)["max_incidence_deg"]
{'type': 'number', 'exclusiveMinimum': 0.0, 'maximum': 90.0}
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, Callable, Literal, get_args, get_origin

__all__ = ["field_schemas"]

_LOW_CANDIDATES = (0.0, 0.01, 1.0)
_HIGH_CANDIDATES = (1.0, 10.0, 64.0, 90.0, 180.0, 360.0)
_HUGE = 1e9


def _accepts(make: Callable[..., Any], name: str, value: Any) -> bool:
    try:
        make(**{name: value})
    except (ValueError, TypeError):
        return False
    return True


def _step(value: float, integer: bool) -> float:
    return 1 if integer else max(abs(value) * 1e-9, 1e-12)   # the next value up or down


def _type_schema(tp: Any) -> tuple[dict[str, Any], bool, bool]:
    """(schema, numeric, integer) of an annotation; None in a union adds null."""
    args = get_args(tp)
    if get_origin(tp) is Literal:
        return {"enum": list(args)}, False, False
    if args and type(None) in args:
        inner = [a for a in args if a is not type(None)]
        schema, numeric, integer = _type_schema(inner[0]) if len(inner) == 1 else ({}, False, False)
        if "type" in schema:
            schema = {**schema, "type": [schema["type"], "null"]}
        return schema, numeric, integer
    if tp is bool:
        return {"type": "boolean"}, False, False
    if tp is int:
        return {"type": "integer"}, True, True
    if tp is float:
        return {"type": "number"}, True, False
    if tp is str:
        return {"type": "string"}, False, False
    return {}, False, False


def field_schemas(make: Callable[..., Any], cls: type, skip: tuple[str, ...] = (),
                  companions: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """Field name -> JSON Schema (type, enum, null, minimum / exclusiveMinimum, maximum) of dataclass `cls`.

    `make(**{field: value})` builds an instance with one field changed (the others default) and
    raises ValueError / TypeError on a bad value. `companions` gives, per field, other fields'
    values to probe it with, where a rule between the two would hide its own bound (``r_max`` is
    probed with ``r_min = 0``).
    """
    hints = typing.get_type_hints(cls)
    out: dict[str, dict[str, Any]] = {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        schema, numeric, integer = _type_schema(hints[f.name])
        extra = (companions or {}).get(f.name, {})
        probe = (lambda **kw: make(**kw, **extra)) if extra else make  # noqa: E731
        if numeric:
            num = int if integer else float
            if not _accepts(probe, f.name, num(-_HUGE)):
                for lo in dict.fromkeys(num(c) for c in _LOW_CANDIDATES):
                    below, above = lo - _step(lo, integer), lo + _step(lo, integer)
                    if _accepts(probe, f.name, lo) and not _accepts(probe, f.name, num(below)):
                        schema["minimum"] = lo
                        break
                    if not integer and not _accepts(probe, f.name, lo) and _accepts(probe, f.name, above):
                        schema["exclusiveMinimum"] = lo
                        break
            if not _accepts(probe, f.name, num(_HUGE)):
                for hi in (num(c) for c in _HIGH_CANDIDATES):
                    if _accepts(probe, f.name, hi) and not _accepts(probe, f.name, num(hi + _step(hi, integer))):
                        schema["maximum"] = hi
                        break
        out[f.name] = schema
    return out
