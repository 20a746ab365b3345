"""Shared fixtures: a small generated dataset and a small trained model (session-wide)."""

import tomllib

import numpy as np
import pytest

import hamnav


def small_generate_config(flights=4, seed=7):
    cfg = tomllib.loads(hamnav.config_text("generate-data.toml"))
    cfg["flights"] = flights
    cfg["seed"] = seed
    cfg["train_windows_per_flight"] = 6
    cfg["test_windows_per_flight"] = 3
    return cfg


def small_train_config(iterations=12):
    """The default model structure with a short Adam-only run."""
    cfg = tomllib.loads(hamnav.config_text("train.toml"))
    cfg["training"]["iterations"] = iterations
    cfg["training"]["optimizer"] = "adam"
    cfg["training"].pop("lm", None)
    cfg["training"]["eval_every"] = 4
    cfg["training"]["checkpoint_every"] = 5
    cfg["training"]["chunk_windows"] = 8
    cfg["training"]["threads"] = 1
    return cfg


@pytest.fixture(scope="session")
def small_data():
    return hamnav.generate_data(small_generate_config())


@pytest.fixture(scope="session")
def trained(small_data, tmp_path_factory):
    """(model, history, run folder) of a short training run."""
    train, test = small_data
    out = tmp_path_factory.mktemp("run") / "train"
    model, history = hamnav.train(small_train_config(), train, test, out=out)
    return model, history, out


@pytest.fixture(scope="session")
def hexarotor():
    return hamnav.Model.hexarotor()


def random_states(n, seed=0, max_angle_rad=0.8):
    """n states with random positions, tilted rotations and velocities: q (n, 12), zeta (n, 6)."""
    rng = np.random.default_rng(seed)
    q = np.zeros((n, 12))
    q[:, :3] = rng.uniform(-2, 2, (n, 3))
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0, max_angle_rad, n)
    for i in range(n):
        k = np.array([[0, -axes[i, 2], axes[i, 1]], [axes[i, 2], 0, -axes[i, 0]], [-axes[i, 1], axes[i, 0], 0]])
        r = np.eye(3) + np.sin(angles[i]) * k + (1 - np.cos(angles[i])) * k @ k
        q[i, 3:] = r.reshape(9)
    zeta = np.concatenate([rng.uniform(-1, 1, (n, 3)), rng.uniform(-2, 2, (n, 3))], axis=1)
    return q, zeta
