"""The fast path of the scenario loader: a plain YAML document read straight from libyaml's
events into Python data, without nodes and without positions.

:mod:`formcli.scenario.yaml_positions` composes every document into nodes and records the
line and column of every key, which costs about 10 us a node (2.3 s for a 10,000-robot
scenario of 200,000 nodes). Most files are *plain*: mappings, lists and untagged scalars,
no anchor, alias, tag or merge key, no key given twice. :func:`read_plain` reads such a
document from libyaml's events in one loop (a few microseconds an event) into the same data
the full loader constructs, with the same YAML 1.2 core schema; for anything else (a file
that is not plain, or not YAML, or near a limit) it returns :data:`NOT_PLAIN` and the full
loader reads the file, so every error and every duplicate key is reported by the full
loader, with its position, exactly as before. The positions of a plain document are
recovered by the full loader only when a problem must be located
(``yaml_positions.Located``).
"""

from __future__ import annotations

import math
import re
from typing import Any

import yaml

try:
    from yaml.cyaml import CParser  # PyYAML built with libyaml (its wheels are)
except ImportError:  # pragma: no cover - a PyYAML without libyaml: the full loader only
    CParser = None

TAG = "tag:yaml.org,2002:"
CORE_NULL = re.compile(r"^(?:~|null|Null|NULL|)$")
CORE_BOOL = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
CORE_INT = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
CORE_FLOAT = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
)
"""The YAML 1.2 core schema's implicit types (the full loader resolves with the same)."""

CORE_MERGE = re.compile(r"^(?:<<)$")

NOT_PLAIN = object()
"""What :func:`read_plain` returns for a document the full loader must read."""


class _NotPlain(Exception):
    """Raised inside :func:`read_plain` to give the document to the full loader."""


def core_float(value: str) -> float:
    """A plain scalar that ``CORE_FLOAT`` matched, as the float it means."""
    if value[-1] not in "fFnN":  # (a number ends in a digit or a point)
        return float(value)
    if value.lstrip("+-").lower() == ".inf":
        return -math.inf if value.startswith("-") else math.inf
    if value.lower() == ".nan":
        return math.nan
    return float(value)


def core_int(value: str) -> int:
    """A plain scalar that ``CORE_INT`` matched, as the integer it means (``ValueError``
    for more digits than Python converts)."""
    if value.startswith(("0o", "0x")):
        return int(value[2:], 8 if value[1] == "o" else 16)
    return int(value)


_NUMBER_START = frozenset("-+0123456789.")


def _plain_scalar(value: str) -> Any:
    """An untagged plain scalar by the core schema: what ``SafeLoader`` resolves it to and
    constructs (each regular expression matches only values that start with the
    characters tested before it, as the resolver's first-character table does)."""
    if not value:
        return None
    first = value[0]
    if first in _NUMBER_START:
        if CORE_INT.match(value):
            return core_int(value)
        if CORE_FLOAT.match(value):
            return core_float(value)
        return value
    if first in "tTfF":
        return value.lower() == "true" if CORE_BOOL.match(value) else value
    if first in "~nN":
        return None if CORE_NULL.match(value) else value
    if first == "<" and CORE_MERGE.match(value):
        raise _NotPlain  # a merge key
    return value


def read_plain(text: str, max_depth: int, max_nodes: int) -> Any:
    """The data of ``text`` when it is one plain YAML document, else :data:`NOT_PLAIN`.

    Plain: one document of mappings, lists and untagged scalars, without anchors, aliases,
    merge keys, directives, complex keys or a key given twice, fewer than ``max_nodes``
    nodes, nesting less than ``max_depth - 1`` deep, only characters YAML allows.

    Parameters
    ----------
    text : str
        The document.
    max_depth, max_nodes : int
        The full loader's limits (:mod:`formcli.scenario.limits`): a document within one
        node of either is not plain, so the full loader judges it.
    """
    if CParser is None or yaml.reader.Reader.NON_PRINTABLE.search(text):
        return NOT_PLAIN
    parser = CParser(text)
    try:
        return _events_to_data(parser, max_depth, max_nodes)
    except (_NotPlain, yaml.YAMLError, ValueError, TypeError, RecursionError):
        return NOT_PLAIN
    finally:
        parser.dispose()


def _events_to_data(parser: Any, max_depth: int, max_nodes: int) -> Any:
    """The loop of :func:`read_plain` (raises ``_NotPlain`` or the parser's errors)."""
    get = parser.get_event
    scalar_event, mapping_start, sequence_start = (
        yaml.ScalarEvent,
        yaml.MappingStartEvent,
        yaml.SequenceStartEvent,
    )
    end_events = (yaml.MappingEndEvent, yaml.SequenceEndEvent)
    if type(get()) is not yaml.StreamStartEvent:
        raise _NotPlain
    start = get()
    if type(start) is not yaml.DocumentStartEvent or start.version or start.tags:
        raise _NotPlain  # no document (an empty file), or directives: the full loader
    # stack of open collections: [container, pending key or _NO_KEY]; a list's key is unused
    stack: list[list[Any]] = []
    root: Any = NOT_PLAIN
    nodes = 0
    limit_depth = max_depth - 1
    no_key = _NO_KEY
    while True:
        event = get()
        kind = type(event)
        if kind in end_events:
            container = stack.pop()[0]
            if not stack:
                root = container
                break
            value: Any = container
        else:
            nodes += 1
            if nodes >= max_nodes or event.anchor is not None:
                raise _NotPlain
            if kind is scalar_event:
                if event.tag is not None:
                    raise _NotPlain
                value = _plain_scalar(event.value) if event.implicit[0] else event.value
                if not stack:
                    root = value
                    break
            elif kind is mapping_start or kind is sequence_start:
                if event.tag is not None or len(stack) + 1 >= limit_depth:
                    raise _NotPlain
                if stack:
                    top = stack[-1]
                    if type(top[0]) is dict and top[1] is no_key:
                        raise _NotPlain  # a list or mapping as a key
                stack.append([{} if kind is mapping_start else [], no_key])
                continue
            else:  # an alias, or anything else
                raise _NotPlain
        top = stack[-1]
        container = top[0]
        if type(container) is list:
            container.append(value)
        elif top[1] is no_key:
            if value in container:
                raise _NotPlain  # a key given twice: the full loader reports it
            top[1] = value
        else:
            container[top[1]] = value
            top[1] = no_key
    if type(get()) is not yaml.DocumentEndEvent or type(get()) is not yaml.StreamEndEvent:
        raise _NotPlain  # more than one document: the full loader's error
    return root


class _NoKey:
    """The pending key of a mapping that waits for its next key."""


_NO_KEY = _NoKey()
