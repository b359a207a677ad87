"""Dotted paths into a scenario's raw data (the YAML as plain dicts and lists).

``mpc.horizon`` is a key of a mapping; in a list of named things (``robots``,
``formation.followers``) a part is the item's ``name`` (``robots.follower1.mass``); in a list
of values a part is an index from 0 (``mpc.Q.0``). Setting a key that the data does not have
yet creates it, and the mappings above it (``noise.position_m`` in a scenario without
``noise``): whether the key is allowed is the scenario validation's job.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from formcli.errors import counted

MISSING: Any = object()
"""What :func:`get_path` returns for a path the data does not have."""


class PathError(ValueError):
    """A path that cannot be followed in the data; ``str()`` says which part and why."""


def split(path: str) -> list[str]:
    """The parts of ``path``; empty parts (``a..b``, a leading dot) are an error."""
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise PathError(f"'{path}' is not a dotted path such as mpc.horizon")
    return parts


def _item(items: list, part: str, where: str) -> int:
    """Index of ``part`` in ``items``: the item named ``part``, or the index ``part``."""
    named = [i for i, item in enumerate(items) if isinstance(item, Mapping) and "name" in item]
    if named:
        for i in named:
            if str(items[i]["name"]) == part:
                return i
        names = ", ".join(str(items[i]["name"]) for i in named)
        raise PathError(f"{where} has no item named '{part}' (names: {names})")
    if part.isdigit() and int(part) < len(items):
        return int(part)
    raise PathError(
        f"{where} is a list of {counted(len(items), 'value')}: '{part}' should be an index "
        f"from 0 to {len(items) - 1}"
    )


def get_path(data: Any, path: str) -> Any:
    """The value at ``path`` in ``data``, or :data:`MISSING` when a key is absent.

    Raises
    ------
    PathError
        A list has no such item, or a part goes below a value that is not a mapping or a list.
    """
    node = data
    done: list[str] = []
    for part in split(path):
        where = ".".join(done) or "the scenario"
        if isinstance(node, Mapping):
            if part not in node:
                return MISSING
            node = node[part]
        elif isinstance(node, list):
            node = node[_item(node, part, where)]
        else:
            raise PathError(f"{where} is a value ({node!r}), it has no field '{part}'")
        done.append(part)
    return node


def set_path(data: dict, path: str, value: Any) -> None:
    """Set ``path`` in ``data`` (in place) to a copy of ``value``, creating missing mappings.

    Raises
    ------
    PathError
        As :func:`get_path`.
    """
    parts = split(path)
    node: Any = data
    for depth, part in enumerate(parts):
        where = ".".join(parts[:depth]) or "the scenario"
        last = depth == len(parts) - 1
        if isinstance(node, dict):
            if last:
                node[part] = copy.deepcopy(value)
                return
            if node.get(part) is None:
                node[part] = {}
            node = node[part]
        elif isinstance(node, list):
            index = _item(node, part, where)
            if last:
                node[index] = copy.deepcopy(value)
                return
            node = node[index]
        else:
            raise PathError(f"{where} is a value ({node!r}), it has no field '{part}'")


def with_values(base: dict, values: Mapping[str, Any]) -> dict:
    """A deep copy of ``base`` with every ``path: value`` of ``values`` set, in order."""
    data = copy.deepcopy(base)
    for path, value in values.items():
        set_path(data, path, value)
    return data
