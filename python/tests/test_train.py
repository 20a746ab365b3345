"""Training: configs as TOML or dict, progress, checkpoints, interruption, determinism."""

import json

import numpy as np
import pytest

import hamnav
from conftest import random_states, small_train_config


def to_toml(d, prefix=""):
    """A tiny TOML writer for the nested dicts of the training config (no tomli_w here)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        else:
            lines.append(f"{k} = {json.dumps(v)}")
    out = "\n".join(lines) + "\n"
    for k, v in tables:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + to_toml(v, prefix=name + ".")
    return out


def test_history_progress_and_loss_decrease(trained, small_data):
    model, history, out = trained
    assert history["status"] == "finished"
    iters = history["iteration"]
    assert iters.dtype.kind in "iu" and iters[-1] == 12
    loss = history["train_loss"]
    assert np.all(np.isfinite(loss)) and loss[-1] < loss[0]
    assert np.isfinite(history["test_loss"]).any()


def test_progress_callback_sees_every_iteration(small_data):
    train, test = small_data
    seen = []
    hamnav.train(small_train_config(iterations=5), train, test, progress=lambda *a: seen.append(a))
    assert [s[0] for s in seen] == [1, 2, 3, 4, 5]
    assert all(s[1] == 5 for s in seen)
    assert all(np.isfinite(s[2]) for s in seen)


def test_toml_and_dict_configs_train_identically(small_data):
    train, test = small_data
    cfg = small_train_config(iterations=4)
    _, h1 = hamnav.train(cfg, train, test)
    _, h2 = hamnav.train(to_toml(cfg), train, test)
    np.testing.assert_array_equal(h1["train_loss"], h2["train_loss"])


def test_checkpoint_loads_to_the_same_model(trained):
    model, _, out = trained
    loaded = hamnav.Model.load(out)
    q, zeta = random_states(5, seed=11)
    np.testing.assert_array_equal(loaded.inverse_mass(q), model.inverse_mass(q))
    np.testing.assert_array_equal(loaded.dynamics(q, zeta, np.zeros(6))[1], model.dynamics(q, zeta, np.zeros(6))[1])
    for name, value in model.tensors().items():
        np.testing.assert_array_equal(loaded.tensors()[name], value)


def test_an_interrupt_stops_with_a_checkpoint(small_data, tmp_path):
    train, test = small_data

    def interrupt(iteration, total, train_loss, test_loss):
        if iteration == 3:
            raise KeyboardInterrupt

    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        hamnav.train(small_train_config(iterations=10), train, test, progress=interrupt, out=out)
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["iteration"] == 3
    assert hamnav.Model.load(out).num_params > 0
    with pytest.raises(hamnav.HamnavError, match="already holds a training run"):
        hamnav.train(small_train_config(iterations=10), train, test, out=out)


def test_bad_configs_are_errors(small_data):
    train, test = small_data
    cfg = small_train_config()
    cfg["training"]["learning_rate"] = -1.0
    with pytest.raises(hamnav.HamnavError, match="learning_rate"):
        hamnav.train(cfg, train, test)
    with pytest.raises(hamnav.HamnavError, match="invalid TOML"):
        hamnav.train("seed = [", train, test)
    with pytest.raises(TypeError):
        hamnav.train(42, train, test)


def test_ctrl_c_stops_training_with_a_checkpoint(small_data, tmp_path):
    """A real SIGINT (as Ctrl-C sends) is seen between iterations through PyErr_CheckSignals."""
    import os
    import signal
    import threading

    train, test = small_data
    out = tmp_path / "run"
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            hamnav.train(small_train_config(iterations=10_000_000), train, test, out=out)
    finally:
        timer.cancel()
    meta = json.loads((out / "checkpoint.json").read_text())
    assert 0 < meta["iteration"] < 10_000_000
