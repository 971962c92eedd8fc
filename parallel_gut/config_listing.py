"""``python -m parallel_gut show SCENE [--set k=v ...]``: the resolved configuration of a
scene, every key with its value and unit, one line each.

The values are the ones a run would use (scene file, its base chain, the preset, then the
``--set`` overrides: parallel_gut/config/loading.py), written as ``--set`` takes them (TOML
values), followed by the unit and the key's documentation from the schema's field metadata
(parallel_gut/config/schema/)::

    ep.dt_s = 0.1  # [s] EP time step ...

The unit is the one the documentation states in brackets (``[cm]``, ``[kPa/cm]``, ``[-]``);
a number whose documentation states none is marked ``[-]`` (a count, a tolerance, a
factor), a string or a flag has none. A list of tables (zones, probes) is listed item by
item: ``geometry.zones[0].kind``.
"""
from __future__ import annotations

import dataclasses
import json
import re
import typing

_UNIT = re.compile(r"\[([-\w/^*. ]+)\]")


def unit(doc: str, value) -> str:
    """The unit a key's documentation states, ``-`` for another number, else ""."""
    found = _UNIT.search(doc)
    if found:
        return found.group(1)
    numbers = list(value.values()) if isinstance(value, dict) else \
        value if isinstance(value, list) else [value]
    if numbers and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       for v in numbers):
        return "-"
    return ""


def toml_value(value) -> str:
    """``value`` in TOML syntax (what ``--set KEY=VALUE`` and scene files take)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return repr(value)


def entries(obj, prefix: str = ""):
    """(key, value, unit, doc) for every leaf key of the configuration dataclass ``obj``."""
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        key, value = f"{prefix}{f.name}", getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from entries(value, key + ".")
            continue
        args = typing.get_args(hints[f.name])
        if isinstance(value, list) and args and dataclasses.is_dataclass(args[0]):
            for i, item in enumerate(value):
                yield from entries(item, f"{key}[{i}].")
            if not value:
                yield key, value, "", f.metadata.get("doc", "")
            continue
        doc = f.metadata.get("doc", "")
        yield key, value, unit(doc, value), doc


def lines(cfg) -> list[str]:
    """The listing of a resolved :class:`~parallel_gut.config.Config`, one line per key."""
    rows = [(f"{key} = {toml_value(value)}", unit_, doc)
            for key, value, unit_, doc in entries(cfg)]
    width = min(60, max(len(assignment) for assignment, _, _ in rows))
    out = []
    for assignment, unit_, doc in rows:
        text = re.sub(r" ([,;:.)])", r"\1", " ".join(_UNIT.sub("", doc, count=1).split()))
        comment = " ".join(part for part in (f"[{unit_}]" if unit_ else "", text) if part)
        out.append(f"{assignment:{width}s}  # {comment}" if comment else assignment)
    return out
