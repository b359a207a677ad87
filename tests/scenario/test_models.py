"""Tests of formcli.scenario.models: the JSON Schema editors read (``formcli schema``) describes
every field, numbers with their unit; the default horizon follows ``simulation.dt``."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator

import numpy as np
import pytest
from cli_helpers import invoke
from pydantic import ValidationError

from formcli import api
from formcli.errors import ScenarioError
from formcli.scenario import Scenario, scenario_from_data
from formcli.scenario.checks import DEFAULT_HORIZON_S, default_horizon, horizon_warnings
from formcli.scenario.models import MPC, Simulation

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


# ------------------------------------------------- the default horizon follows simulation.dt

PAIR = {
    "robots": [{"name": "leader"}, {"name": "f", "initial_state": {"x": -1.0}}],
    "formation": {
        "followers": [{"name": "f", "leader": "leader", "distance": 1.0, "angle_deg": 90}]
    },
}


def _pair(dt: float, duration: float = 30.0, **mpc: object) -> dict:
    return {**PAIR, "mpc": mpc, "simulation": {"dt": dt, "duration": duration}}


@pytest.mark.parametrize(
    ("dt", "steps", "starts"),
    [
        (0.05, 60, (0, 1, 3, 7, 15, 30)),  # the defaults as tuned: unchanged
        (0.1, 30, (0, 1, 2, 3, 7, 15)),
        (0.2, 15, (0, 1, 2, 3, 4, 8)),
        (0.5, 6, (0, 1, 2, 3, 4, 5)),
    ],
)
def test_an_unset_horizon_is_three_seconds_of_steps(dt, steps, starts) -> None:
    scenario = Scenario.model_validate(_pair(dt))
    assert scenario.mpc.horizon == steps and default_horizon(dt) == steps
    assert steps * dt == pytest.approx(DEFAULT_HORIZON_S)
    settings = scenario.mpc.settings()
    assert (settings.horizon, settings.control_horizon) == (steps, 6)
    assert settings.move_starts == starts  # over the first half (0..N-1 when N <= 6)
    if steps >= 12:  # the last move halfway, 1.5 s, to within a step
        assert starts[-1] * dt == pytest.approx(DEFAULT_HORIZON_S / 2, abs=dt)
    assert "horizon" not in scenario.mpc.model_fields_set
    assert scenario.warnings() == []


def test_a_horizon_set_in_the_file_is_steps_at_any_dt() -> None:
    assert Scenario.model_validate(_pair(0.5, horizon=60)).mpc.horizon == 60
    assert Scenario.model_validate(_pair(0.05, horizon=60)).mpc.horizon == 60
    assert Scenario.model_validate(_pair(1.5, horizon=2)).mpc.horizon == 2  # the user's choice
    assert Scenario.model_validate(_pair(0.2, horizon=None)).mpc.horizon == 15  # null: default
    assert MPC().horizon is None and MPC().at_dt(0.2).horizon == 15
    assert MPC(horizon=7).at_dt(0.2).horizon == 7
    with pytest.raises(ValueError, match="mpc.horizon is not set"):
        MPC().settings()


def test_a_dt_too_coarse_for_the_default_horizon_is_an_error() -> None:
    assert default_horizon(1.2) == 3 and default_horizon(1.21) == 2
    Scenario.model_validate(_pair(1.0))  # 3 steps: steers (a warning, below)
    with pytest.raises(ValidationError) as caught:
        Scenario.model_validate(_pair(1.5))
    (error,) = caught.value.errors()
    assert error["loc"] == ("simulation", "dt")
    for words in (
        "too coarse for the default controller",
        "2 steps of dt = 1.5 s",
        "3 steps later",
        "use dt <= 1 s",
        "set mpc.horizon",
    ):
        assert words in error["msg"]


def test_a_control_horizon_beyond_the_default_horizon_names_it() -> None:
    with pytest.raises(ValidationError) as caught:
        Scenario.model_validate(_pair(0.5, control_horizon=10))
    (error,) = caught.value.errors()
    assert error["loc"] == ("mpc", "control_horizon")
    assert "found 10" in error["msg"] and "6 steps of dt = 0.5 s" in error["msg"]
    # the bound is the default horizon of this dt, not that of 0.05 s (60 steps)
    assert Scenario.model_validate(_pair(0.02, 10.0, control_horizon=100)).mpc.moves == 100


def test_a_coarse_dt_is_a_warning_only_for_the_default_horizon() -> None:
    ((loc, message),) = Scenario.model_validate(_pair(1.0)).warnings()
    assert loc == ("simulation", "dt")
    assert "3 steps of dt = 1 s" in message and "dt <= 0.5 s" in message
    assert horizon_warnings(None, 0.5) == [] and len(horizon_warnings(None, 0.55)) == 1
    assert Scenario.model_validate(_pair(1.0, horizon=3)).warnings() == []


def test_file_data_keeps_an_unset_horizon_unset() -> None:
    scenario = Scenario.model_validate(_pair(0.05))
    coarser = scenario.model_copy(update={"simulation": Simulation(dt=0.2, duration=30.0)})
    assert coarser.file_data()["mpc"]["horizon"] is None
    assert api.load(coarser).scenario.mpc.horizon == 15  # follows the new dt
    assert Scenario.model_validate(coarser.model_dump()).mpc.horizon == 60  # the steps dumped
    fixed = Scenario.model_validate(_pair(0.05, horizon=60))
    assert (
        fixed.model_copy(update={"simulation": Simulation(dt=0.2)}).file_data()["mpc"]["horizon"]
        == 60
    )


def test_a_coarse_dt_is_reported_with_the_other_problems() -> None:
    data = _pair(1.5)
    data["robots"][0]["mass"] = -1.0
    with pytest.raises(ScenarioError) as caught:
        scenario_from_data(data)
    found = {p.location: p.message for p in caught.value.problems}
    assert set(found) == {"robots.0.mass", "simulation.dt"}
    assert "use dt <= 1 s" in found["simulation.dt"]


def _control_order_by_scans(scenario: Scenario) -> list[str]:
    """The control order as it was computed before issue 22: the first robot in file
    order whose leader is placed, found by scanning the list again after each placement."""
    done: set[str] = set()
    pending = list(scenario.robots)
    order = []
    while pending:
        for robot in pending:
            f = scenario.follower(robot.name)
            if f is None or f.leader in done:
                done.add(robot.name)
                pending.remove(robot)
                order.append(robot.name)
                break
    return order


@pytest.mark.parametrize("seed", range(6))
def test_control_order_is_that_of_the_scans_on_random_trees(seed):
    """The one-pass order (a heap by file index) is the order of the old scans, robot for
    robot, on random trees of 1-3 roots listed in random file order."""
    rng = np.random.default_rng(seed)
    count = int(rng.integers(2, 40))
    roots = int(rng.integers(1, min(3, count) + 1))
    leaders = {i: int(rng.integers(0, i)) for i in range(roots, count)}  # a leader comes first
    names = [f"r{i}" for i in range(count)]
    file_order = rng.permutation(count)
    data = {
        "robots": [{"name": names[i], "initial_state": {"x": 3.0 * i}} for i in file_order],
        "formation": {
            "followers": [
                {"name": names[i], "leader": names[j], "distance": 1.0, "angle_deg": 90.0}
                for i, j in leaders.items()
            ]
        },
        "leader_reference": {"type": "line", "start": [0.0, 0.0], "heading_deg": 0.0},
    }
    for i in range(1, roots):  # the other roots track goals of their own
        data["robots"][list(file_order).index(i)]["reference"] = {
            "type": "goal",
            "point": [50.0, 0.0],
        }
    scenario = Scenario.model_validate(data)
    assert [r.name for r in scenario.control_order()] == _control_order_by_scans(scenario)
