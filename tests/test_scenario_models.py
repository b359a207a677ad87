"""Tests of formcli.scenario.models: the JSON Schema editors read (``formcli schema``) describes
every field, numbers with their unit."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

from cli_helpers import invoke

# A unit in parentheses, as every numeric field's description states it: "(m)", "(N·m per
# step)", "(1/(N·m)²)", "(steps)", "(unit of the limited quantity)"...
UNIT = re.compile(r"\((?:[^()]|\([^()]*\))+\)")


def _schema() -> dict:
    result = invoke("schema")
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def _properties(node: object, where: str = "") -> Iterator[tuple[str, dict]]:
    """Every property of every object schema in ``node`` (``MODEL.field`` for a model of
    ``$defs``), nested ones included; defaults are values, not schemas, and are skipped."""
    if isinstance(node, dict):
        for name, prop in node.get("properties", {}).items():
            path = f"{where}.{name}" if where else name
            yield path, prop
            yield from _properties(prop, path)
        for name, model in node.get("$defs", {}).items():
            yield from _properties(model, name)
        for key, value in node.items():
            if key not in ("properties", "$defs", "default", "examples"):
                yield from _properties(value, where)
    elif isinstance(node, list):
        for item in node:
            yield from _properties(item, where)


def _types(prop: object) -> set[str]:
    """JSON types a property's values can have (through anyOf/oneOf/items, not $ref)."""
    found: set[str] = set()
    if isinstance(prop, dict):
        kind = prop.get("type")
        found |= set(kind) if isinstance(kind, list) else {kind} if kind else set()
        for key in ("anyOf", "oneOf", "allOf", "prefixItems"):
            for member in prop.get(key, []):
                found |= _types(member)
        if "items" in prop:
            found |= _types(prop["items"])
    return found


def test_the_walk_sees_every_section_and_nested_fields() -> None:
    names = {name for name, _ in _properties(_schema())}
    for expected in ("robots", "mpc", "Robot.mass", "InitialState.heading_deg", "Circle.radius"):
        assert expected in names


def test_every_property_has_a_description() -> None:
    missing = [
        name
        for name, prop in _properties(_schema())
        if not isinstance(prop.get("description"), str) or not prop["description"].strip()
    ]
    assert missing == []


def test_every_numeric_property_states_its_unit() -> None:
    without = [
        f"{name}: {prop.get('description')!r}"
        for name, prop in _properties(_schema())
        if _types(prop) & {"number", "integer"} and not UNIT.search(prop.get("description", ""))
    ]
    assert without == []


def test_units_of_some_fields() -> None:
    defs = _schema()["$defs"]
    expected = {
        ("Robot", "mass"): "(kg)",
        ("Robot", "inertia"): "(kg·m²)",
        ("Robot", "initial_torque"): "(N·m)",
        ("InitialState", "heading_deg"): "(deg)",
        ("InitialState", "omega"): "(rad/s)",
        ("Follower", "distance"): "(m)",
        ("Simulation", "dt"): "(s)",
        ("MPC", "horizon"): "(steps)",
        ("MPC", "torque_limits"): "(N·m)",
        ("Circle", "start_angle_deg"): "(deg)",
        ("StraightQuadratic", "curvature"): "(1/m)",
    }
    for (model, field), unit in expected.items():
        assert unit in defs[model]["properties"][field]["description"], (model, field)


def test_the_unit_check_catches_a_number_without_unit() -> None:
    schema = {"properties": {"mass": {"type": "number", "description": "Mass."}}}
    [(name, prop)] = list(_properties(schema))
    assert name == "mass" and _types(prop) == {"number"} and not UNIT.search(prop["description"])
