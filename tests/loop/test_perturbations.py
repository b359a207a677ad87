"""Perturbations: off by default, deterministic from their seeds, one independent of another."""

from __future__ import annotations

import numpy as np
import pytest

from formcli.loop.perturbations import Perturbations, perturbations
from formcli.scenario import Scenario


def scenario(paper_data, **changes) -> Scenario:
    return Scenario.model_validate({**paper_data, **changes})


def states(count: int = 3) -> np.ndarray:
    return np.tile(np.array([1.0, 2.0, 0.3, 0.8, 0.01]), (count, 1))


def test_off_by_default(paper_data):
    s = scenario(paper_data)
    assert perturbations(s, s.robots) is None


def test_noise_is_seeded_gaussian_and_leaves_speeds_alone(paper_data):
    s = scenario(paper_data, noise={"position_m": 0.05, "heading_deg": 2.0, "seed": 4})
    a, b = Perturbations(s, s.robots), Perturbations(s, s.robots)
    own, seen = a.measure(states())
    own2, seen2 = b.measure(states())
    np.testing.assert_array_equal(own, own2)
    np.testing.assert_array_equal(seen, seen2)
    assert not np.allclose(own[:, :3], seen[:, :3])  # independent draws
    np.testing.assert_array_equal(own[:, 3:], states()[:, 3:])
    many = np.concatenate([a.measure(states(100))[0] - states(100) for _ in range(50)])
    assert np.std(many[:, 0]) == pytest.approx(0.05, rel=0.05)
    assert np.rad2deg(np.std(many[:, 2])) == pytest.approx(2.0, rel=0.05)
    other = Perturbations(scenario(paper_data, noise={"position_m": 0.05, "seed": 5}), s.robots)
    assert not np.allclose(other.measure(states())[0], own2)
    summary = a.summary()["noise"]
    assert summary["seed"] == 4 and 0.05 < summary["max_position_noise_m"] < 0.5


def test_disturbance_and_noise_draw_from_their_own_seeds(paper_data):
    noise = {"position_m": 0.01, "seed": 1}
    s1 = scenario(paper_data, noise=noise)
    s2 = scenario(paper_data, noise=noise, disturbance={"torque_nm": 0.01, "bias_nm": [0.1, -0.1]})
    p1, p2 = Perturbations(s1, s1.robots), Perturbations(s2, s2.robots)
    torques = np.zeros((3, 2))
    assert p1.applied(torques) is torques
    disturbed = p2.applied(torques)
    assert np.mean(disturbed[:, 0]) == pytest.approx(0.1, abs=0.05)
    assert np.mean(disturbed[:, 1]) == pytest.approx(-0.1, abs=0.05)
    np.testing.assert_array_equal(p1.measure(states())[0], p2.measure(states())[0])


def test_plant_mismatch_changes_the_plant_not_the_model(paper_data):
    paper_data["robots"][1]["plant"] = {"mass": 2.4, "inertia": 0.8}
    s = scenario(paper_data)
    p = perturbations(s, s.robots)
    assert p is not None
    np.testing.assert_array_equal(p.plant_consts[1], [2.4, 0.05, 0.05, 0.8])
    np.testing.assert_array_equal(p.plant_consts[0], [2.0, 0.05, 0.05, 1.0])
    assert s.robots[1].params().mass == 2.0
    assert p.summary() == {"plant": {"follower1": {"mass": 2.4, "inertia": 0.8}}}
    own, seen = p.measure(states())
    assert own is seen  # no noise: the true states


# ------------------------------------------------------------------ in the closed loop


def run(data: dict, steps: int = 30) -> tuple[list, dict]:
    from formcli.loop.closed_loop import ClosedLoop

    loop = ClosedLoop(Scenario.model_validate(data))
    return [loop.step() for _ in range(steps)], loop.summary()


def positions(records: list, name: str) -> np.ndarray:
    return np.array([[r.state[:2] for r in rec.robots if r.name == name][0] for rec in records])


def test_noise_perturbs_the_run_deterministically_and_the_records_stay_true(paper_data):
    nominal, summary = run(paper_data)
    assert "perturbations" not in summary
    noisy_data = {**paper_data, "noise": {"position_m": 0.02, "heading_deg": 0.5, "seed": 1}}
    noisy, summary = run(noisy_data)
    again, _ = run(noisy_data)
    other, _ = run({**noisy_data, "noise": {**noisy_data["noise"], "seed": 2}})
    np.testing.assert_array_equal(positions(noisy, "follower1"), positions(again, "follower1"))
    deviation = np.abs(positions(noisy, "follower1") - positions(nominal, "follower1")).max()
    assert 1e-4 < deviation < 0.5
    assert not np.array_equal(positions(noisy, "follower1"), positions(other, "follower1"))
    # step 0's record is the true initial state, not a measurement
    np.testing.assert_array_equal(noisy[0].robots[0].state, nominal[0].robots[0].state)
    assert summary["perturbations"]["noise"]["seed"] == 1
    assert summary["perturbations"]["noise"]["max_position_noise_m"] > 0.02


def test_the_plant_steps_with_its_own_constants_and_disturbed_torques(paper_data):
    from formcli.model.robot import step

    paper_data["robots"][1]["plant"] = {"mass": 2.6, "inertia": 0.7}
    data = {**paper_data, "disturbance": {"bias_nm": [0.02, -0.01]}}
    records, summary = run(data, steps=3)
    s = Scenario.model_validate(data)
    for k in range(2):
        for robot in s.robots:
            now = next(r for r in records[k].robots if r.name == robot.name)
            then = next(r for r in records[k + 1].robots if r.name == robot.name)
            applied = now.torque + np.array([0.02, -0.01])  # the record keeps the command
            expected = step(robot.plant_params(), now.state, applied, s.simulation.dt)
            np.testing.assert_allclose(then.state, expected, rtol=1e-12, atol=1e-15)
    assert summary["perturbations"]["plant"] == {"follower1": {"mass": 2.6, "inertia": 0.7}}
    assert summary["perturbations"]["disturbance"]["bias_nm"] == [0.02, -0.01]


def test_noise_reaches_the_level_by_level_path_too(paper_data):
    paper_data["formation"]["information"] = "plan"  # QPs solved a level at a time
    nominal, _ = run(paper_data, steps=15)
    noisy_data = {**paper_data, "noise": {"position_m": 0.01, "seed": 3}}
    noisy, _ = run(noisy_data, steps=15)
    again, _ = run(noisy_data, steps=15)
    np.testing.assert_array_equal(positions(noisy, "follower2"), positions(again, "follower2"))
    assert not np.allclose(positions(noisy, "follower2"), positions(nominal, "follower2"))
