"""Navigation: a short forest flight with each safety method, from a dict scenario."""

import json

import numpy as np
import pytest

import hamnav


def short_forest():
    cfg = hamnav.scenario_config("forest")
    cfg["goal"]["position_m"] = [12.0, 20.0, 1.5]
    cfg["run"]["timeout_s"] = 60.0
    return cfg


@pytest.mark.parametrize("method", ["governor", "direct", "cbf-qp"])
def test_short_flight(method, hexarotor):
    summary, traj = hamnav.navigate(short_forest(), model=hexarotor, method=method)
    assert summary["method"] == method and summary["model"] == "true"
    assert summary["status"] in {"reached", "collision", "timeout", "no_path"}
    k = summary["control_steps"]
    assert traj["t_s"].shape == (k,) and traj["position_m"].shape == (k, 3)
    assert traj["rotation"].shape == (k, 3, 3) and len(traj["status"]) == k
    np.testing.assert_allclose(traj["t_s"][1] - traj["t_s"][0], 1.0 / 120.0, rtol=1e-9)
    # The trajectory agrees with the summary.
    assert traj["true_distance_m"].min() >= summary["min_true_distance_m"] - 1e-12
    if method == "governor":
        assert summary["status"] == "reached"
        assert summary["min_clearance_m"] > 0
        assert summary["negative_delta_e_steps"] == 0
        assert traj["delta_e_m2"].min() >= 0
        np.testing.assert_allclose(traj["position_m"][-1], [12.0, 20.0, 1.5], atol=0.1)


def test_named_scenario_path_and_outputs(tmp_path):
    cfg_dir = hamnav.config_dir()
    path = f"{cfg_dir}/navigate-forest.toml"
    cfg = short_forest()
    cfg["run"]["timeout_s"] = 1.0  # a second is enough to check the outputs
    summary, _ = hamnav.navigate(cfg, method="governor", out=tmp_path / "run", no_log=True)
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written["status"] == summary["status"] == "timeout"
    assert written["control_steps"] == summary["control_steps"]
    assert "name = \"forest\"" in open(path).read()


def test_bad_inputs():
    with pytest.raises(ValueError, match="method"):
        hamnav.navigate(short_forest(), method="teleport")
    cfg = short_forest()
    cfg["goal"]["position_m"] = [500.0, 20.0, 1.5]
    with pytest.raises(hamnav.HamnavError, match="goal.position_m"):
        hamnav.navigate(cfg)
    with pytest.raises(hamnav.HamnavError, match="cannot read"):
        hamnav.navigate("/nonexistent/scenario.toml")


def test_ctrl_c_stops_a_flight():
    """A real SIGINT during a long flight sets the loop's stop flag and raises KeyboardInterrupt."""
    import os
    import signal
    import threading
    import time

    cfg = hamnav.scenario_config("forest")
    timer = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    start = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            hamnav.navigate(cfg)
    finally:
        timer.cancel()
    # The whole flight takes far longer than the second before the signal and the stop after it.
    assert time.perf_counter() - start < 30.0
