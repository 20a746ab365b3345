"""The Gymnasium environment hamnav/Navigate-v0."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hamnav
from hamnav.envs import NavigateEnv


@pytest.mark.parametrize("kwargs", [dict(action="reference", safety=True), dict(action="wrench", safety=False)])
def test_check_env(kwargs):
    env = NavigateEnv(timeout_s=5.0, **kwargs)
    check_env(env, skip_render_check=True)


def test_registered():
    env = gym.make("hamnav/Navigate-v0", timeout_s=2.0)
    obs, info = env.reset(seed=1)
    assert obs.shape == (21 + 4 * 32,) and obs.dtype == np.float64
    assert env.observation_space.contains(obs)


def test_observation_layout():
    env = NavigateEnv(lidar_beams=2, lidar_azimuths=8, timeout_s=2.0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (21 + 16,)
    cfg = hamnav.scenario_config("forest")
    np.testing.assert_allclose(obs[:3], cfg["start"]["position_m"])
    np.testing.assert_allclose(obs[3:12], np.eye(3).reshape(9), atol=1e-15)
    np.testing.assert_allclose(obs[18:21], np.subtract(cfg["goal"]["position_m"], cfg["start"]["position_m"]))
    assert np.all(obs[21:] > 0) and np.all(obs[21:] <= cfg["lidar"]["range_m"])


def test_the_safety_layer_keeps_a_greedy_agent_clear():
    """Pushing the reference straight at the goal through the forest never collides with the
    safety layer, and the margin of the reference in force stays non-negative."""
    env = NavigateEnv(safety=True, timeout_s=20.0)
    obs, _ = env.reset(seed=0)
    goal = env.goal_m
    total, statuses, min_de = 0.0, set(), np.inf
    for _ in range(200):
        direction = goal - obs[:3]
        action = direction / max(np.linalg.norm(direction), 1e-9)
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        statuses.add(info["status"])
        min_de = min(min_de, info["min_delta_e_m2"])
        assert info["min_clearance_m"] > 0
        if terminated or truncated:
            break
    assert "collision" not in statuses
    assert min_de >= 0
    assert total > 0  # it made progress towards the goal


def test_wrench_hover_and_step_after_the_end():
    env = NavigateEnv(action="wrench", safety=False, timeout_s=0.3)
    obs0, _ = env.reset(seed=0)
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.zeros(6))
    assert truncated and not terminated
    # Zero action is gravity compensation: the robot hovers in place.
    np.testing.assert_allclose(obs[:3], obs0[:3], atol=1e-9)
    with pytest.raises(ValueError, match="reset"):
        env.step(np.zeros(6))


def test_invalid_arguments():
    with pytest.raises(ValueError, match="safety layer"):
        NavigateEnv(action="wrench", safety=True)
    with pytest.raises(ValueError, match="action"):
        NavigateEnv(action="thrust")
