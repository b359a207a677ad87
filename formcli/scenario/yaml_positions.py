"""Read YAML safely and keep where every key and item stands in the file.

The text is composed into nodes by a ``yaml.SafeLoader`` (no Python tags, no code), the nodes are
constructed into plain data by the same loader, and the nodes are walked once to record the
line and column of every mapping key and sequence item by its *path* (the tuple of keys and
indices from the top, as a Pydantic error location reads). Error messages can then point at
``file:line:column``.

Duplicate keys (which YAML loaders silently collapse to the last one) are reported as
problems. Scalars are read with the YAML 1.2 core schema (``true``/``false`` only are booleans,
``yes``, ``on`` and ``1:20`` are text; ``017`` is 17, octal is ``0o17``) and only its tags are
constructed (no ``!!timestamp``, ``!!binary``, ``!!set``...). Merge keys (``<<``) are kept.

Hostile documents end in an error, never in a crash or a hang (the limits are in
:mod:`formcli.scenario.limits`): nesting deeper than ``MAX_DEPTH`` (aliases and merges expanded) and
more than ``MAX_NODES`` nodes (aliases counted at every use) are refused while composing or
before anything walks, constructs or validates the document; so is an alias that refers to
its own anchor (``robots: &r [*r]``), which would expand without end.
"""

from __future__ import annotations

from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import yaml

from formcli.scenario import yaml_plain
from formcli.scenario.limits import MAX_DEPTH, MAX_NODES

Path_ = tuple[Hashable, ...]
_MERGE_TAG = "tag:yaml.org,2002:merge"


_TAG = yaml_plain.TAG
_CORE_NULL = yaml_plain.CORE_NULL
_CORE_BOOL = yaml_plain.CORE_BOOL
_CORE_INT = yaml_plain.CORE_INT
_CORE_FLOAT = yaml_plain.CORE_FLOAT


class SafeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with the YAML 1.2 core schema for scalars and a bounded composer.

    Implicit types: null (``~``, ``null``, empty), booleans (``true``, ``false`` in three
    spellings), integers (decimal, ``0o`` octal, ``0x`` hex), floats (``1.5``, ``1e3``,
    ``.inf``, ``.nan``); everything else is a string (``yes``, ``on``, ``1:20``,
    ``2024-01-01``). The same rules hold for explicit ``!!bool``, ``!!int`` and ``!!float``
    tags; tags outside the core schema are refused. Composing refuses nesting deeper than
    ``MAX_DEPTH`` and more than ``MAX_NODES`` nodes as soon as it meets them.
    """

    yaml_implicit_resolvers: dict = {}
    yaml_constructors: dict = {}

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._composed = 0

    def compose_node(self, parent: yaml.Node | None, index: object) -> yaml.Node:
        if self.check_event(yaml.AliasEvent):
            return super().compose_node(parent, index)
        self._depth += 1
        self._composed += 1
        if self._depth > MAX_DEPTH:
            raise TooLargeError(_too_deep(), Position.of(self.peek_event().start_mark))
        if self._composed > MAX_NODES:
            raise TooLargeError(_too_many(), Position.of(self.peek_event().start_mark))
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _scalar_error(node: yaml.Node, kind: str, rule: str) -> yaml.constructor.ConstructorError:
    text = (
        node.value
        if len(node.value) <= 40
        else f"{node.value[:30]}... ({len(node.value)} characters)"
    )
    return yaml.constructor.ConstructorError(
        None, None, f"{text!r} is not {kind} ({rule})", node.start_mark
    )


def _construct_bool(loader: SafeLoader, node: yaml.ScalarNode) -> bool:
    value = loader.construct_scalar(node)
    if not _CORE_BOOL.match(value):
        raise _scalar_error(node, "a boolean", "YAML 1.2: true or false")
    return value.lower() == "true"


def _construct_int(loader: SafeLoader, node: yaml.ScalarNode) -> int:
    value = loader.construct_scalar(node)
    if not _CORE_INT.match(value):
        raise _scalar_error(node, "an integer", "YAML 1.2: decimal digits, 0o octal or 0x hex")
    try:
        return yaml_plain.core_int(value)
    except ValueError as exc:  # more digits than Python converts
        raise _scalar_error(node, "a usable integer", str(exc)) from None


def _construct_float(loader: SafeLoader, node: yaml.ScalarNode) -> float:
    value = loader.construct_scalar(node)
    if not _CORE_FLOAT.match(value):
        raise _scalar_error(node, "a number", "YAML 1.2: such as 1.5, -2e-3, .inf or .nan")
    return yaml_plain.core_float(value)


def _construct_other(loader: SafeLoader, node: yaml.Node) -> None:
    raise yaml.constructor.ConstructorError(
        None,
        None,
        f"could not determine a constructor for the tag {node.tag!r}: a scenario holds "
        "only mappings, lists, strings, numbers, booleans and null",
        node.start_mark,
    )


for _tag, _pattern, _first in (
    ("null", _CORE_NULL, ["~", "n", "N", ""]),
    ("bool", _CORE_BOOL, list("tTfF")),
    ("int", _CORE_INT, list("-+0123456789")),
    ("float", _CORE_FLOAT, list("-+0123456789.")),
    ("merge", yaml_plain.CORE_MERGE, ["<"]),
):
    SafeLoader.add_implicit_resolver(_TAG + _tag, _pattern, _first)
for _tag, _constructor in (
    ("null", yaml.SafeLoader.construct_yaml_null),
    ("bool", _construct_bool),
    ("int", _construct_int),
    ("float", _construct_float),
    ("str", yaml.SafeLoader.construct_yaml_str),
    ("seq", yaml.SafeLoader.construct_yaml_seq),
    ("map", yaml.SafeLoader.construct_yaml_map),
    (None, _construct_other),
):
    SafeLoader.add_constructor(None if _tag is None else _TAG + _tag, _constructor)


_CParser = yaml_plain.CParser  # None for a PyYAML built without libyaml


class _LibyamlLoader(SafeLoader):
    """:class:`SafeLoader` reading its events from libyaml (``yaml.CParser``), 20-40 times
    faster than PyYAML's own scanner and parser (a 10,000-robot scenario is 200,000 nodes):
    the composing (its bounds), the positions and the construction stay :class:`SafeLoader`'s.
    A document libyaml refuses is read again by :class:`SafeLoader`, whose message is the
    one reported."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)  # (its reader refuses the characters YAML does not allow)
        self._events = _CParser(stream)
        # the parser's own methods, bound: a Python method around each would cost a frame
        # per event (a third of the whole load)
        self.check_event = self._events.check_event
        self.peek_event = self._events.peek_event
        self.get_event = self._events.get_event

    def dispose(self) -> None:
        self._events.dispose()
        super().dispose()


class SafeDumper(yaml.SafeDumper):
    """``yaml.SafeDumper`` that quotes every string that :class:`SafeLoader` or a YAML 1.1
    reader would take for another type (``"0o17"``, ``"1e3"`` as well as ``"yes"``), so
    that data written with it reads back as the same data."""


for _tag, _pattern, _first in (
    ("null", _CORE_NULL, ["~", "n", "N", ""]),
    ("bool", _CORE_BOOL, list("tTfF")),
    ("int", _CORE_INT, list("-+0123456789")),
    ("float", _CORE_FLOAT, list("-+0123456789.")),
):
    SafeDumper.add_implicit_resolver(_TAG + _tag, _pattern, _first)


def _too_deep() -> str:
    return (
        f"nests lists and mappings more than {MAX_DEPTH} deep (aliases and merges expanded); "
        "a scenario nests 5 deep"
    )


def _too_many() -> str:
    return (
        f"expands to more than {MAX_NODES:,} YAML nodes (aliases are counted at every use); "
        "a scenario is much smaller"
    )


class Position(NamedTuple):
    """A place in the text: 1-based ``line`` and ``column`` (a named tuple: a file of
    10,000 robots has 600,000 of them, and a tuple is made five times faster than a frozen
    dataclass)."""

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
    """The document is nested too deep, has or expands to too many nodes, or an alias refers
    to its own anchor; ``position`` is where (None if unknown)."""

    def __init__(self, message: str, position: Position | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.position = position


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

    def without_positions(self) -> Located:
        """The same document with its field paths but no positions (for data that was not
        a file: its text was written by formcli, the user never saw its lines)."""
        return Located(self.data, dict.fromkeys(self.keys), {}, self.mappings, [])


class _PlainLocated(Located):
    """The :class:`Located` of a plain document (:mod:`formcli.scenario.yaml_plain`): its
    data at once, its positions composed by the full loader when first asked for (an
    error or a warning to locate), never for a file that validates without one."""

    def __init__(self, data: Any, text: str, positions: bool = True) -> None:
        self.data = data
        self.duplicates = []  # (a key given twice is not plain)
        self._text = text
        self._positions = positions
        self._full: Located | None = None

    def _located(self) -> Located:
        if self._full is None:
            full = _load_located(self._text)
            self._full = full if self._positions else full.without_positions()
        return self._full

    keys = property(lambda self: self._located().keys)  # type: ignore[assignment]
    values = property(lambda self: self._located().values)  # type: ignore[assignment]
    mappings = property(lambda self: self._located().mappings)  # type: ignore[assignment]

    def without_positions(self) -> Located:
        return _PlainLocated(self.data, self._text, positions=False)


def load(text: str) -> Located:
    """Parse ``text`` (one YAML document) with the safe loader, keeping positions.

    A plain document (no anchors, tags, merge keys or duplicate keys: most files) is read
    from libyaml's events at once and its positions only when first asked for
    (:mod:`formcli.scenario.yaml_plain`); any other is composed into nodes and walked here,
    and every error is this full loader's.

    Raises
    ------
    YAMLSyntaxError
        The text is not YAML (or holds more than one document, a tag outside the core
        schema, a scalar its tag does not read, or a bad merge key such as ``<<: 5``).
    TooLargeError
        The document nests deeper than ``MAX_DEPTH``, has or expands to more than
        ``MAX_NODES`` nodes, or holds an alias inside its own anchor.
    """
    data = yaml_plain.read_plain(text, MAX_DEPTH, MAX_NODES)
    if data is not yaml_plain.NOT_PLAIN:
        return _PlainLocated(data, text)
    return _load_located(text)


def _load_located(text: str) -> Located:
    """:func:`load` by the full loader: libyaml's events composed into nodes, their
    positions walked; PyYAML's own parser when libyaml refuses the text (its message)."""
    if _CParser is not None:
        try:
            return _load(_LibyamlLoader, text)
        except YAMLSyntaxError:
            pass  # PyYAML's own message below
    return _load(SafeLoader, text)


def _load(kind: type[SafeLoader], text: str) -> Located:
    """:func:`load` with the loader ``kind``."""
    try:
        loader = kind(text)
    except yaml.reader.ReaderError as exc:  # a character YAML does not allow
        before = text[: exc.position]
        where = Position(before.count("\n") + 1, len(before) - before.rfind("\n"))
        code = exc.character if isinstance(exc.character, int) else ord(exc.character)
        raise YAMLSyntaxError(f"character U+{code:04X} is not allowed in YAML", where) from None
    try:
        try:
            node = loader.get_single_node()
            if node is None:
                return Located(data=None, values={(): Position(1, 1)})
            _check_graph(node)
            located = Located(data=None)
            _walk(loader, node, (), located)
            located.data = loader.construct_document(node)
        except yaml.MarkedYAMLError as exc:
            raise YAMLSyntaxError(_describe(exc), _mark(exc)) from None
        except yaml.YAMLError as exc:
            raise YAMLSyntaxError(str(exc), None) from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, TooLargeError):
                raise
            # e.g. a list or mapping used as a mapping key
            raise YAMLSyntaxError(f"cannot be read as data ({exc})", None) from None
        except RecursionError:  # not expected within MAX_DEPTH; never a traceback
            raise TooLargeError(_too_deep()) from None
        return located
    finally:
        loader.dispose()


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def _check_graph(root: yaml.Node) -> None:
    """Refuse a composed document that nests too deep, expands to too many nodes or refers
    to itself, walking it as it expands (aliases and merges followed) without recursion; the
    work is bounded by ``MAX_NODES``."""
    stack = [(root, iter(_children(root)))]
    on_path = {id(root)}
    count = 1
    while stack:
        node, children = stack[-1]
        child = next(children, None)
        if child is None:
            stack.pop()
            on_path.discard(id(node))
            continue
        where = Position.of(child.start_mark)
        if id(child) in on_path:
            anchor = f" &{child.anchor}" if getattr(child, "anchor", None) else ""
            raise TooLargeError(
                f"an alias refers to its own anchor{anchor} (the {child.id} at line "
                f"{where.line}, column {where.column}): the document would expand without end",
                where,
            )
        count += 1
        if count > MAX_NODES:
            raise TooLargeError(_too_many(), where)
        if len(stack) >= MAX_DEPTH:
            raise TooLargeError(_too_deep(), where)
        grandchildren = _children(child)
        if grandchildren:
            stack.append((child, iter(grandchildren)))
            on_path.add(id(child))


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


def _walk(loader: yaml.SafeLoader, node: yaml.Node, path: Path_, out: Located) -> None:
    """Record the positions of ``node``'s keys and items (``_check_graph`` bounds its depth)."""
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
            _walk(loader, value_node, child, out)
    elif isinstance(node, yaml.SequenceNode):
        for index, item in enumerate(node.value):
            child = (*path, index)
            out.keys[child] = Position.of(item.start_mark)
            out.values[child] = Position.of(item.start_mark)
            _walk(loader, item, child, out)
