"""Tests of formcli.safety: the safety verdict of a run, from its log and from its states."""

from __future__ import annotations

import json

import all_pairs
import numpy as np
import pytest
from cli_helpers import invoke

import formcli
from formcli import safety
from formcli.log.reader import read_log, summarize, summarize_file
from formcli.safety import Body, Obstacle, SafetyTracker, SafetyVerdict, signed_distance
from formcli.scenario.obstacles import CircleObstacle, MovingCircle, Polygon, Wall

HEAD_ON = {
    "name": "head-on",
    "description": "a robot with a follower driven head-on into another robot, avoidance off",
    "robots": [
        {"name": "a", "initial_state": {"x": 0.0, "speed": 1.0}},
        {"name": "f", "initial_state": {"x": -1.0, "speed": 1.0}},
        {
            "name": "b",
            "initial_state": {"x": 10.0, "heading_deg": 180.0, "speed": 1.0},
            "reference": {"type": "goal", "point": [-6.0, 0.0], "speed": 1.0},
        },
    ],
    "formation": {
        "convention": "heading",
        "followers": [{"name": "f", "leader": "a", "distance": 1.0, "angle_deg": 180.0}],
    },
    "leader_reference": {"type": "line", "speed": 1.0},
    "safety": {"avoid_robots": False},
    "simulation": {"dt": 0.05, "duration": 10.0},
}
"""``a`` (and ``f`` 1 m behind it) along +x, ``b`` along -x on the same line: with avoidance
off they drive through each other, ``b`` meeting ``a`` at t = 5 s and ``f`` at t = 5.5 s."""


def test_robots_driven_head_on_collide_and_strict_exits_4(write_scenario, tmp_path):
    path = write_scenario(HEAD_ON)
    out = tmp_path / "head-on.mcap"
    result = invoke("run", path, "--out", out, "--strict")
    assert result.exit_code == 4, result.output
    assert "COLLISION: a and b overlap at t = " in result.output
    assert "--strict: the run was not safe: bodies overlapped at" in result.output
    # the formation was held at the end, but the line must not read "formation reached"
    assert "formation reached" not in result.output
    assert "formation held at the end only, the run was NOT safe" in result.output
    summary = json.loads(invoke("inspect", out, "--json").output)
    s = summary["safety"]
    assert s["safe"] is False and summary["formation"]["reached"] is True
    # the centres pass within a few cm, far inside the 0.2 m the two bodies need
    assert s["min_pair_distance_m"] < 0.05
    assert sorted(s["min_pair"]["robots"]) in (["a", "b"], ["b", "f"])
    # each pair overlaps while its centres are within 0.2 m at 2 m/s closing: about 4 steps
    assert s["collisions"] >= 6 and s["robot_pairs_overlapping"] >= 6
    assert s["first_collision"]["robots"] == ["a", "b"]
    assert 4.6 < s["first_collision"]["time_s"] < 5.1  # they touch at about 4.9 s
    assert s["robots"]["b"]["collision_steps"] >= 6 and s["robots"]["f"]["collision_steps"] >= 3
    assert s["first_collision"]["overlap_m"] > 0
    # the log's own verdict (written by the run) is the one inspect recomputes from its states
    assert read_log(out).result.extra["safety"] == s
    assert "COLLISION: a and b overlap at t = " in invoke("inspect", out).output
    run = formcli.read_run(out)
    assert run.safety.to_json() == s and not run.safety.safe
    assert any(line.startswith("COLLISION") for line in run.verdict_lines())


def test_the_same_robots_kept_apart_read_no_collision(write_scenario, tmp_path):
    data = json.loads(json.dumps(HEAD_ON))
    data["robots"][2]["initial_state"]["y"] = 2.0  # b on a parallel line 2 m to the side
    data["robots"][2]["reference"]["point"] = [-6.0, 2.0]
    out = tmp_path / "apart.mcap"
    result = invoke("run", write_scenario(data), "--out", out, "--strict")
    assert result.exit_code == 0, result.output
    assert "formation reached" in result.output
    assert "no collision; closest pair " in result.output
    s = json.loads(invoke("inspect", out, "--json").output)["safety"]
    assert s["safe"] and s["collisions"] == 0
    assert sorted(s["min_pair"]["robots"]) == ["a", "f"]  # f keeps 1 m behind a
    assert 1.8 < s["robots"]["b"]["min_distance_m"] <= 2.05  # b passes 2 m to their side


def test_a_robot_over_its_speed_limit_is_counted(write_scenario, tmp_path):
    """A robot starting at 1.5 m/s with a 0.6 m/s top speed is over it at step 0 whatever
    its controller does next."""
    data = {
        "name": "fast-start",
        "robots": [
            {"name": "r", "initial_state": {"speed": 1.5}, "speed_limits": [-0.2, 0.6]},
        ],
        "leader_reference": {"type": "line", "speed": 0.5},
        "simulation": {"dt": 0.05, "duration": 1.0},
    }
    out = tmp_path / "fast.mcap"
    result = invoke("run", write_scenario(data), "--out", out, "--strict")
    assert result.exit_code == 4, result.output
    assert "LIMIT exceeded: speed at" in result.output
    s = json.loads(invoke("inspect", out, "--json").output)["safety"]
    assert not s["safe"] and s["collisions"] == 0
    assert s["limit_violations"]["speed"] >= 1
    first = s["first_limit_violation"]
    assert (first["robot"], first["kind"], first["time_s"]) == ("r", "speed", 0.0)
    assert first["value"] == pytest.approx(1.5) and first["limit"] == 0.6
    assert s["robots"]["r"]["speed"][1] == pytest.approx(1.5)


def test_a_formation_broken_at_a_sharp_corner_does_not_read_reached(write_scenario, tmp_path):
    """A column of three round a 90 deg corner: the slots swing round with the leader, the
    followers leave them (measured: 0.16 m and 14-18 deg, against 0.01 m / 0.5 deg) and
    settle again long before the end."""
    data = {
        "name": "corner",
        "robots": [
            {"name": "leader", "initial_state": {"speed": 1.0}},
            {"name": "f1", "initial_state": {"x": -1.0, "speed": 1.0}},
            {"name": "f2", "initial_state": {"x": -2.0, "speed": 1.0}},
        ],
        "formation": {
            "convention": "heading",
            "followers": [
                {"name": "f1", "leader": "leader", "distance": 1.0, "angle_deg": 180.0},
                {"name": "f2", "leader": "f1", "distance": 1.0, "angle_deg": 180.0},
            ],
        },
        "leader_reference": {"type": "waypoints", "points": [[0, 0], [6, 0], [6, 40]]},
        "simulation": {"dt": 0.05, "duration": 30.0},
    }
    out = tmp_path / "corner.mcap"
    result = invoke("run", write_scenario(data), "--out", out)
    assert result.exit_code == 0, result.output
    assert "formation reached" not in result.output
    assert "it broke mid-run (f1 up to" in result.output
    formation = json.loads(invoke("inspect", out, "--json").output)["formation"]
    assert formation["broken_after_settling"] == ["f1", "f2"]
    for name in ("f1", "f2"):
        f = formation["robots"][name]
        assert f["first_settled_at_s"] == 0.0  # they start in their slots
        assert f["max_angle_error_after_first_settle_deg"] > 4.0  # 8x the tolerance
        assert f["max_angle_error_after_deg"] <= 0.5  # and hold them at the end


# ------------------------------------------------------------------ the tracker itself


def _fleet(n: int, k: int, seed: int = 0) -> tuple:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, np.sqrt(n) * 1.2, (k, n, 2))
    speed = rng.uniform(-0.5, 2.5, (k, n))
    omega = rng.uniform(-1.5, 1.5, (k, n))
    bodies = [
        Body(f"r{i}", 0.1 + 0.05 * (i % 3), (-0.2, 2.0), 1.0 if i % 4 else None) for i in range(n)
    ]
    return np.arange(k) * 0.05, xy, speed, omega, bodies


OBSTACLES = [
    Obstacle("circle", center=(5.0, 5.0), radius=1.0),
    Obstacle("polygon", points=((1.0, 1.0), (3.0, 1.0), (3.5, 2.0), (1.0, 2.5))),
    Obstacle("wall", points=((0.0, 8.0), (10.0, 8.5)), thickness=0.2),
    Obstacle("moving_circle", center=(0.0, 0.0), radius=0.5, velocity=(1.0, 2.0)),
]


def _every_pair(monkeypatch) -> None:
    """From now on trackers judge every pair in numpy (``tests/all_pairs.py``) instead of
    ``proximity.closest_pairs``; the cache of the last step's pairs is emptied."""
    monkeypatch.setattr(
        SafetyTracker,
        "_step_pairs_of",
        lambda self, xy: all_pairs.closest_pairs(xy, self.radius, safety.TIE_M),
    )
    safety._LAST_PAIRS[0] = None


def test_the_verdict_finds_what_every_pair_finds(monkeypatch):
    time_s, xy, speed, omega, bodies = _fleet(120, 12)
    safety._LAST_PAIRS[0] = None  # (the last step searched by another test)
    cells = SafetyTracker(bodies, OBSTACLES)
    for s in range(len(time_s)):  # one step at a time, as a run adds them
        cells.add(time_s[s : s + 1], xy[s : s + 1], speed[s : s + 1], omega[s : s + 1])
    _every_pair(monkeypatch)
    every = SafetyTracker(bodies, OBSTACLES)
    every.add(time_s, xy, speed, omega)  # (a block, as the log's reader adds them)
    a, b = every.verdict().to_json(), cells.verdict().to_json()
    assert a["collisions"] > 0 and a["robot_pairs_overlapping"] > 0  # a dense, unsafe fleet
    # (distances to 1e-12 m: numpy's hypot and the kernel's libm may differ in the last bit
    # on some CPUs; every count, name and time exactly)
    assert a.keys() == b.keys() and a["robots"].keys() == b["robots"].keys()
    for key in ("collisions", "robot_pairs_overlapping", "limit_violations"):
        assert a[key] == b[key], key
    gap = a["min_pair"].pop("gap_m")
    assert gap == pytest.approx(b["min_pair"].pop("gap_m"), abs=1e-12)
    assert a["min_pair"] == b["min_pair"]
    assert a["min_pair_distance_m"] == pytest.approx(b["min_pair_distance_m"], abs=1e-12)
    for name in a["robots"]:
        ra, rb = a["robots"][name], b["robots"][name]
        assert ra["nearest"] == rb["nearest"] and ra["collision_steps"] == rb["collision_steps"]
        assert ra["min_distance_m"] == pytest.approx(rb["min_distance_m"], abs=1e-12)


def test_the_contacts_of_a_step_are_those_of_every_pair(monkeypatch):
    """``contacts`` (the log's collision events, every step) asks for the pairs close enough
    to overlap only: the same overlaps, in the same order, as every pair."""
    time_s, xy, _, _, bodies = _fleet(120, 6)
    xy[:, 7] = np.nan  # a robot without a position
    safety._LAST_PAIRS[0] = None  # (the last step searched by another test)
    cells = SafetyTracker(bodies, OBSTACLES)
    found = [cells.contacts(t, xy[s]) for s, t in enumerate(time_s)]
    _every_pair(monkeypatch)
    every = SafetyTracker(bodies, OBSTACLES)
    expected = [every.contacts(t, xy[s]) for s, t in enumerate(time_s)]
    assert sum(len(pairs) for pairs, _ in expected) > 10  # a dense fleet
    for (pairs_a, inside_a), (pairs_b, inside_b) in zip(expected, found, strict=True):
        assert [p[:2] for p in pairs_a] == [p[:2] for p in pairs_b] and inside_a == inside_b
        np.testing.assert_allclose([p[2] for p in pairs_a], [p[2] for p in pairs_b], atol=1e-12)


@pytest.mark.parametrize("rounding", [-1e-13, 1e-13])
def test_a_tie_within_rounding_names_the_first_robot_and_step(rounding):
    """Found in review: the paper's two followers sit symmetrically about their leader, at
    distances that differ by rounding (3.5e-14 m), so which of them the verdict named the
    leader's nearest (in the golden log) came down to rounding, which differs between CPUs.
    Within ``TIE_M`` the first robot and the first step are named, whichever side of the tie
    rounding falls on."""
    # leader, then its two followers mirrored about its path (the second off by `rounding`),
    # then a far robot, a third neighbour to choose from
    xy = np.array([[0.0, 0.0], [-0.6, 1.04], [-0.6, -1.04 - rounding], [50.0, 50.0]])
    steps = np.stack([xy, xy])
    steps[1, 2, 1] += rounding  # the second step closer or farther by rounding only
    bodies = [Body(name, 0.1) for name in ("lead", "left", "right", "far")]
    tracker = SafetyTracker(bodies)
    for s in range(2):
        tracker.add(np.array([0.05 * s]), steps[s : s + 1], np.zeros((1, 4)), np.zeros((1, 4)))
    verdict = tracker.verdict().to_json()
    assert verdict["robots"]["lead"]["nearest"] == "left"
    assert verdict["min_pair"]["robots"] == ["lead", "left"]
    assert verdict["min_pair"]["time_s"] == 0.0
    clear = safety.SafetyTracker(bodies, [Obstacle("circle", center=(-3.0, 0.0), radius=0.5)])
    clear.add(np.array([0.0]), steps[:1], np.zeros((1, 4)), np.zeros((1, 4)))
    assert clear.verdict().to_json()["min_obstacle"]["robot"] == "left"


def test_the_worst_limit_violation_of_each_kind_is_named_beside_the_first():
    """Found on an 8 x 8 grid: the line named only the first violation (2.06 m/s), while a
    robot reversed at -1.19 m/s (limit -0.2) for seconds. Fed in two blocks, as the log's
    reader feeds it: the worst is the largest excess beyond a limit, either bound, over the
    whole run; the first robot of a tie."""
    bodies = [Body(n, 0.1, speed_limits=(-0.2, 2.0), turn_rate_limit=1.0) for n in "abc"]
    tracker = SafetyTracker(bodies)
    far = np.array([[[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]]])
    speeds = [[2.1, 1.0, 1.0], [1.0, -0.9, -0.9], [1.0, 3.0, 1.0], [1.0, 1.0, 1.0]]
    omegas = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.5], [0.0, -1.5, 0.0]]
    for block in ((0, 2), (2, 4)):
        k = np.arange(*block)
        tracker.add(0.05 * k, np.repeat(far, len(k), 0), np.array(speeds)[k], np.array(omegas)[k])
    verdict = tracker.verdict()
    assert verdict.first_limit_violation["value"] == 2.1
    worst = verdict.worst_limit_violations
    assert (worst["speed"]["robot"], worst["speed"]["value"]) == ("b", 3.0)
    assert worst["speed"]["excess"] == pytest.approx(1.0)
    assert (worst["turn_rate"]["robot"], worst["turn_rate"]["time_s"]) == ("c", 0.1)
    line = verdict.line()
    assert "first a speed 2.10 m/s against 2 at t = 0.00 s" in line
    assert "worst b speed 3.00 m/s against 2 at t = 0.10 s" in line
    assert "worst c turn rate 1.50 rad/s against 1 at t = 0.10 s" in line
    assert SafetyVerdict.from_json(verdict.to_json()).line() == line


def test_over_limits_reads_nan_as_within_and_infinities_as_beyond_without_a_warning():
    """A robot without limits is never over; NaN (a robot a step lacks) is not over either,
    and comparing it warns of nothing (warnings are errors here)."""
    import warnings

    bodies = [
        Body("a", 0.1, speed_limits=(-0.2, 2.0), turn_rate_limit=1.0),
        Body("b", 0.1),
        Body("c", 0.1, speed_limits=(-0.2, 2.0), turn_rate_limit=1.0),
        Body("d", 0.1, speed_limits=(-0.2, 2.0), turn_rate_limit=1.0),
    ]
    tracker = SafetyTracker(bodies)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fast, turn = tracker.over_limits(
            np.array([np.nan, 1e300, -np.inf, 2.0 + 0.5 * safety.SPEED_TOLERANCE]),
            np.array([np.nan, -1e300, np.inf, -1.0 - 0.5 * safety.TURN_RATE_TOLERANCE]),
        )
    assert fast.tolist() == [False, False, True, False]
    assert turn.tolist() == [False, False, True, False]
    fast, turn = tracker.over_limits(
        np.array([2.0 + 2 * safety.SPEED_TOLERANCE, 0.0, -0.2 - 2 * safety.SPEED_TOLERANCE, 0.0]),
        np.array([0.0, 0.0, 0.0, 1.0 + 2 * safety.TURN_RATE_TOLERANCE]),
    )
    assert fast.tolist() == [True, False, True, False]
    assert turn.tolist() == [False, False, False, True]


def test_closest_pair_and_overlaps_match_a_brute_force_count():
    from scipy.spatial.distance import pdist, squareform

    time_s, xy, speed, omega, bodies = _fleet(60, 5, seed=3)
    tracker = SafetyTracker(bodies)
    tracker.add(time_s, xy, speed, omega)
    verdict = tracker.verdict()
    radius = np.array([b.radius for b in bodies])
    reach = radius[:, None] + radius[None, :]
    gaps = []
    overlapping = 0
    for s in range(len(time_s)):
        d = squareform(pdist(xy[s]))
        g = d - reach
        np.fill_diagonal(g, np.inf)
        gaps.append(g.min())
        overlapping += int(np.triu(g < 0, 1).sum())  # each pair once
    assert verdict.min_pair["gap_m"] == pytest.approx(min(gaps), abs=1e-12)
    assert verdict.robot_pairs_overlapping == overlapping
    assert verdict.collisions == sum(1 for g in gaps if g < 0)


def test_obstacle_distances_agree_with_the_scenario_models():
    """The verdict's signed distances against the models' own (``formcli.scenario.obstacles``, the
    MPC's rows), on points inside, outside and near every shape."""
    models = [
        CircleObstacle(type="circle", center=(5.0, 5.0), radius=1.0),
        Polygon(type="polygon", points=[(1.0, 1.0), (3.0, 1.0), (3.5, 2.0), (1.0, 2.5)]),
        Wall(type="wall", points=[(0.0, 8.0), (10.0, 8.5)], thickness=0.2),
        MovingCircle(type="moving_circle", center=(0.0, 0.0), radius=0.5, velocity=(1.0, 2.0)),
    ]
    rng = np.random.default_rng(1)
    points = rng.uniform(-1.0, 11.0, (400, 2))
    times = rng.uniform(0.0, 4.0, 400)
    for model, obstacle in zip(models, OBSTACLES, strict=True):
        assert Obstacle.from_json(model.model_dump()) == obstacle
        want, _ = model.distance_and_normal(points, times)
        got = np.array(
            [
                signed_distance(obstacle, p[None, None, :], np.array([t]))[0, 0]
                for p, t in zip(points, times, strict=True)
            ]
        )
        np.testing.assert_allclose(got, want, atol=1e-12)
        assert (got < 0).any() or obstacle.kind == "wall"  # some points inside


def test_a_body_inside_an_obstacle_is_a_collision_and_clearances_are_kept():
    bodies = [Body("a", 0.1), Body("b", 0.2)]
    tracker = SafetyTracker(bodies, [OBSTACLES[0]])
    xy = np.array([[[5.0, 6.5], [0.0, 0.0]], [[5.0, 6.05], [0.0, 3.0]]])  # a 0.05 m in at k = 1
    zeros = np.zeros((2, 2))
    tracker.add(np.array([0.0, 0.05]), xy, zeros, zeros)
    v = tracker.verdict()
    assert v.collisions == 1 and v.obstacle_contacts == 1
    assert v.first_collision == {
        "robots": ["a"],
        "obstacle": 0,
        "time_s": 0.05,
        "overlap_m": pytest.approx(0.05),
    }
    assert v.min_obstacle_clearance_m == pytest.approx(-0.05)
    assert v.robots["a"].collision_steps == 1 and v.robots["b"].collision_steps == 0
    assert "COLLISION: a and obstacles[0] (circle) overlap at t = 0.05 s, 1 step" in v.line()
    assert SafetyVerdict.from_json(json.loads(json.dumps(v.to_json()))) == v


def test_the_streamed_summary_judges_as_the_whole_log(write_scenario, tmp_path):
    """More steps than one block (256), collisions in the middle: the same verdict."""
    data = json.loads(json.dumps(HEAD_ON))
    data["simulation"]["duration"] = 20.0  # 400 steps; the meetings at 5 and 5.5 s
    out = tmp_path / "long.mcap"
    assert invoke("run", write_scenario(data), "--out", out).exit_code == 0
    whole = summarize(read_log(out))
    assert whole["safety"]["collisions"] > 0
    assert summarize_file(out)["safety"] == whole["safety"]


def test_the_cost_per_robot_stays_flat_for_large_fleets():
    """The grid of cells: 2000 robots are not judged pair by pair. Counted, not timed: the
    pairs whose gaps are kept per step stay a few per robot."""
    time_s, xy, speed, omega, bodies = _fleet(2000, 2, seed=5)
    tracker = SafetyTracker(bodies)
    measured = []
    original = tracker._step_pairs_of

    def counting(points):
        out = original(points)
        measured.append(out[4].size)
        return out

    tracker._step_pairs_of = counting
    tracker.add(time_s, xy, speed, omega)
    assert measured and max(measured) < 5 * 2000  # against 2 million pairs


def test_a_wedge_whose_wings_swap_without_avoidance_collides(write_scenario, tmp_path):
    """The issue's first row: two followers start on each other's side of their leader.
    Mirror images of each other, they meet on the leader's line (measured: 0.02 m apart,
    against the 0.2 m their bodies need)."""
    data = {
        "name": "swap",
        "robots": [
            {"name": "leader", "initial_state": {"speed": 1.0}},
            {"name": "l", "initial_state": {"x": -1.0, "y": -1.0, "speed": 1.0}},
            {"name": "r", "initial_state": {"x": -1.0, "y": 1.0, "speed": 1.0}},
        ],
        "formation": {
            "convention": "heading",
            "followers": [
                {"name": "l", "leader": "leader", "distance": 1.4142, "angle_deg": 135.0},
                {"name": "r", "leader": "leader", "distance": 1.4142, "angle_deg": -135.0},
            ],
        },
        "leader_reference": {"type": "line", "speed": 1.0},
        "safety": {"avoid_robots": False},
        "simulation": {"dt": 0.05, "duration": 15.0},
    }
    out = tmp_path / "swap.mcap"
    result = invoke("run", write_scenario(data), "--out", out, "--strict")
    assert result.exit_code == 4, result.output
    assert "COLLISION: l and r overlap at t = " in result.output
    assert "formation reached" not in result.output
    s = json.loads(invoke("inspect", out, "--json").output)["safety"]
    assert sorted(s["min_pair"]["robots"]) == ["l", "r"] and s["min_pair_distance_m"] < 0.1


@pytest.mark.parametrize(
    "shape",
    [
        CircleObstacle(type="circle", center=(1.0, -0.5), radius=0.4),
        MovingCircle(type="moving_circle", center=(0.0, 1.0), radius=0.3, velocity=(0.5, 0.0)),
        Wall(type="wall", points=[(-1.0, 0.0), (1.0, 1.0)], thickness=0.2),
        Polygon(type="polygon", points=[(0.0, 0.0), (0.0, 1.0), (1.0, 1.5), (1.5, 0.0)]),
    ],
)
def test_the_rows_and_the_verdict_measure_obstacles_alike(shape):
    """The MPC's rows (the scenario's shapes) and the verdict (the log's records) share one
    geometry: the same signed distances inside and outside."""
    rng = np.random.default_rng(7)
    xy = rng.uniform(-2.0, 2.5, (6, 40, 2))
    times = np.linspace(0.0, 3.0, 6)
    record = Obstacle.from_json(shape.model_dump())
    verdict = signed_distance(record, xy, times)
    rows = np.array([shape.distance_and_normal(xy[k], np.full(40, times[k]))[0] for k in range(6)])
    assert (verdict < 0).any() and (verdict > 0).any()
    np.testing.assert_allclose(rows, verdict, atol=1e-12)


def test_a_steps_pairs_are_found_once_for_the_verdict_and_the_contacts(monkeypatch):
    """The run's verdict (``add_step``) and the log's contacts of the same step, each with
    its own tracker, search once; the contacts are those of a search of their own, and
    other positions (the next step) or other radii search again."""
    time_s, xy, speed, omega, bodies = _fleet(300, 2, seed=2)
    built = []
    compute = SafetyTracker._step_pairs_of

    def counting(self, points):
        built.append(len(points))
        return compute(self, points)

    verdict, log = SafetyTracker(bodies), SafetyTracker(bodies)
    alone = [SafetyTracker(bodies).contacts(float(time_s[s]), xy[s]) for s in range(2)]
    monkeypatch.setattr(SafetyTracker, "_step_pairs_of", counting)
    for s in range(2):
        state = np.column_stack([xy[s], np.zeros(300), speed[s], omega[s]])
        verdict.add_step(float(time_s[s]), state)
        assert log.contacts(float(time_s[s]), xy[s]) == alone[s]
        assert len(built) == s + 1
    assert alone[1][0]  # (random positions: some bodies overlap)
    other = [Body(b.name, b.radius + 0.01, b.speed_limits, b.turn_rate_limit) for b in bodies]
    SafetyTracker(other).contacts(float(time_s[1]), xy[1])
    assert len(built) == 3
