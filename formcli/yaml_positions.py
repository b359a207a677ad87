"""Read YAML safely and keep where every key and item stands in the file.

The text is composed into nodes by a ``yaml.SafeLoader`` (no Python tags, no code), the nodes are
constructed into plain data by the same loader, and the nodes are walked once to record the
line and column of every mapping key and sequence item by its *path* (the tuple of keys and
indices from the top, as a Pydantic error location reads). Error messages can then point at
``file:line:column``.

Duplicate keys (which YAML loaders silently collapse to the last one) are reported as
problems, and a document whose aliases expand to more than :data:`MAX_NODES` nodes is refused
before anything walks or validates it.
"""

from __future__ import annotations

import re
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import yaml

MAX_NODES = 200_000
"""Largest number of nodes (aliases counted at every use) a scenario file may expand to."""

Path_ = tuple[Hashable, ...]
_MERGE_TAG = "tag:yaml.org,2002:merge"


class SafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that also reads ``1e3`` and ``1.0e-3`` as numbers (as YAML 1.2 does;
    YAML 1.1 wants a dot and a signed exponent, and reads them as text otherwise)."""


SafeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


@dataclass(frozen=True)
class Position:
    """A place in the text: 1-based ``line`` and ``column``."""

    line: int
    column: int

    @classmethod
    def of(cls, mark: yaml.Mark) -> Position:
        return cls(mark.line + 1, mark.column + 1)


class YAMLSyntaxError(ValueError):
    """The text is not YAML; ``position`` is where the parser gave up (None if unknown)."""

    def __init__(self, message: str, position: Position | None) -> None:
        super().__init__(message)
        self.message = message
        self.position = position


class TooLargeError(ValueError):
    """The document expands to more than :data:`MAX_NODES` nodes."""


@dataclass(frozen=True)
class Duplicate:
    """A key given twice in one mapping; YAML keeps the last value."""

    path: Path_
    first: Position
    again: Position


@dataclass
class Located:
    """A YAML document and the positions of its parts.

    Attributes
    ----------
    data : object
        The document as plain Python data (dicts, lists, scalars).
    keys : dict
        Path -> position of the key (mapping entries) or of the item (sequence entries).
    values : dict
        Path -> position of the value node (``()`` is the document itself).
    mappings : set
        Paths whose value is a mapping.
    duplicates : list[Duplicate]
        Keys given more than once.
    """

    data: Any
    keys: dict[Path_, Position] = field(default_factory=dict)
    values: dict[Path_, Position] = field(default_factory=dict)
    mappings: set[Path_] = field(default_factory=set)
    duplicates: list[Duplicate] = field(default_factory=list)

    def resolve(self, loc: Sequence[Hashable]) -> tuple[Path_, Position | None]:
        """The file path of a validation location, and the position to report for it.

        Parts of ``loc`` that are not keys of the file are variant tags and are dropped
        (``leader_reference.circle.radius`` is ``leader_reference.radius`` in the file), but
        for a last part that a mapping lacks: that is a missing key; it ends the path and
        the position is that of the mapping's own key (of the document's start at the top).
        A last part under a scalar is the member of a union (``solver.options.tol.float``)
        and is dropped too. Otherwise the position is that of the last key or item found.
        """
        path: Path_ = ()
        for i, part in enumerate(loc):
            candidate = (*path, part)
            if candidate in self.keys:
                path = candidate
            elif i == len(loc) - 1 and path in self.mappings:
                return candidate, self.keys.get(path, self.values.get(path))
        if path:
            return path, self.keys.get(path)
        return path, self.values.get(())

    def position(self, path: Sequence[Hashable]) -> Position | None:
        """Position of ``path`` or of its deepest ancestor in the file."""
        path = tuple(path)
        while path:
            if path in self.keys:
                return self.keys[path]
            path = path[:-1]
        return self.values.get(())


def load(text: str) -> Located:
    """Parse ``text`` (one YAML document) with the safe loader, keeping positions.

    Raises
    ------
    YAMLSyntaxError
        The text is not YAML (or holds more than one document, or a tag the safe loader
        does not construct).
    TooLargeError
        The document expands to more than :data:`MAX_NODES` nodes.
    """
    try:
        loader = SafeLoader(text)
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow
        before = text[: exc.position]
        where = Position(before.count("\n") + 1, len(before) - before.rfind("\n"))
        code = exc.character if isinstance(exc.character, int) else ord(exc.character)
        raise YAMLSyntaxError(f"character U+{code:04X} is not allowed in YAML", where) from None
    try:
        try:
            node = loader.get_single_node()
        except yaml.MarkedYAMLError as exc:
            raise YAMLSyntaxError(_describe(exc), _mark(exc)) from None
        except yaml.YAMLError as exc:
            raise YAMLSyntaxError(str(exc), None) from None
        if node is None:
            return Located(data=None, values={(): Position(1, 1)})
        located = Located(data=None)
        _walk(loader, node, (), located, [0])
        try:
            located.data = loader.construct_document(node)
        except yaml.MarkedYAMLError as exc:
            raise YAMLSyntaxError(_describe(exc), _mark(exc)) from None
        except (yaml.YAMLError, TypeError, ValueError) as exc:
            # e.g. a list or mapping used as a mapping key
            raise YAMLSyntaxError(f"cannot be read as data ({exc})", None) from None
        return located
    finally:
        loader.dispose()


def _mark(exc: yaml.MarkedYAMLError) -> Position | None:
    mark = exc.problem_mark or exc.context_mark
    return None if mark is None else Position.of(mark)


def _describe(exc: yaml.MarkedYAMLError) -> str:
    problem = exc.problem or "syntax error"
    if exc.context and exc.context_mark is not None and exc.context_mark != exc.problem_mark:
        mark = Position.of(exc.context_mark)
        return f"{problem} ({exc.context} at line {mark.line}, column {mark.column})"
    if exc.context:
        return f"{problem} ({exc.context})"
    return problem


def _key(loader: yaml.SafeLoader, node: yaml.Node) -> Hashable:
    if isinstance(node, yaml.ScalarNode):
        try:
            value = loader.construct_object(node)
        except yaml.YAMLError:
            return node.value
        return value if isinstance(value, Hashable) else node.value
    return f"<{node.id} key at line {node.start_mark.line + 1}>"


def _walk(
    loader: yaml.SafeLoader, node: yaml.Node, path: Path_, out: Located, count: list[int]
) -> None:
    count[0] += 1
    if count[0] > MAX_NODES:
        raise TooLargeError(
            f"expands to more than {MAX_NODES} YAML nodes (aliases are counted at every use); "
            "a scenario is much smaller"
        )
    out.values.setdefault(path, Position.of(node.start_mark))
    if isinstance(node, yaml.MappingNode):
        out.mappings.add(path)
        seen: dict[Hashable, Position] = {}
        for key_node, _ in node.value:  # the mapping's own keys, before merging `<<` ones
            if key_node.tag == _MERGE_TAG:
                continue
            key = _key(loader, key_node)
            here = Position.of(key_node.start_mark)
            if key in seen:
                out.duplicates.append(Duplicate((*path, key), seen[key], here))
            seen[key] = here
        loader.flatten_mapping(node)  # resolve `<<` merge keys as the constructor will
        for key_node, value_node in node.value:  # merged keys first, own keys override them
            child = (*path, _key(loader, key_node))
            out.keys[child] = Position.of(key_node.start_mark)
            out.values[child] = Position.of(value_node.start_mark)
            _walk(loader, value_node, child, out, count)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            child = (*path, index)
            out.keys[child] = Position.of(item.start_mark)
            out.values[child] = Position.of(item.start_mark)
            _walk(loader, item, child, out, count)
