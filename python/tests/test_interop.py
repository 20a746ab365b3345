"""Interop: SE3HamDL-style arrays and the safetensors weights read with NumPy."""

import json

import numpy as np
import pytest

import hamnav
from conftest import random_states
from hamnav.interop import from_se3hamdl, inverse_mass_from_tensors, mlp_forward, read_safetensors, to_se3hamdl


def test_se3hamdl_arrays_round_trip(small_data):
    train, _ = small_data
    arr = to_se3hamdl(train)
    flights = len(set(train.flight))
    assert arr.shape == (flights, train.steps + 1, len(train) // flights, 18 + train.input_dim)
    dt = float(train.t[0, 1] - train.t[0, 0])
    back = from_se3hamdl(arr, dt_s=dt, input_dim=6)
    assert len(back) == len(train) and back.steps == train.steps
    np.testing.assert_allclose(back.q, train.q, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.zeta, train.zeta)
    np.testing.assert_array_equal(back.u, train.u)
    np.testing.assert_allclose(back.position_offset_m, train.position_offset_m, rtol=0, atol=0)
    assert back.flight == train.flight and back.index == train.index
    # Times restart at 0 per flight with the window period N dt.
    np.testing.assert_allclose(back.t - back.t[:, :1], train.t - train.t[:, :1], rtol=0, atol=1e-12)


def test_se3hamdl_world_velocities_are_rotated_into_the_body(small_data):
    train, _ = small_data
    arr = to_se3hamdl(train)
    world = arr.copy()
    r = arr[..., 3:12].reshape(arr.shape[:3] + (3, 3))
    world[..., 12:15] = np.einsum("...ij,...j->...i", r, arr[..., 12:15])
    back = from_se3hamdl(world, dt_s=1 / 120, input_dim=6, velocity_frame="world")
    np.testing.assert_allclose(back.zeta, train.zeta, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="expected"):
        from_se3hamdl(arr[..., :20], dt_s=0.01, input_dim=6)
    bad = arr.copy()
    bad[0, 2, 0, 18] += 1.0
    with pytest.raises(ValueError, match="constant"):
        from_se3hamdl(bad, dt_s=0.01, input_dim=6)


def test_safetensors_weights_match_the_model(trained):
    model, _, out = trained
    meta = json.loads((out / "checkpoint.json").read_text())
    path = out / meta["files"] / "model.safetensors"
    tensors = read_safetensors(path)
    expected = model.tensors()
    assert sorted(tensors) == sorted(expected)
    for k, v in expected.items():
        np.testing.assert_array_equal(tensors[k], v)


def test_numpy_forward_of_the_weights_reproduces_the_model(trained):
    model, _, _ = trained
    tensors = model.tensors()
    cfg = model.config()
    q, _ = random_states(16, seed=21)
    # Relative to the matrix's size: off-diagonal entries are sums with cancellation, where a
    # release build's fused multiply-adds and NumPy differ by ~1e-13 (entry-relative 3e-12).
    expected = model.inverse_mass(q)
    np.testing.assert_allclose(
        inverse_mass_from_tensors(tensors, cfg, q), expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max()
    )
    # B(q)[i, j] is a fixed scale times the network's output i + 6 j.
    o = mlp_forward(tensors, "input_matrix", q[:, 3:12])
    b = model.input_matrix(q)
    o_matrix = o.reshape(16, 6, 6).transpose(0, 2, 1)  # column-major outputs
    ratio = b / o_matrix
    np.testing.assert_allclose(ratio, np.broadcast_to(ratio[0], ratio.shape), rtol=1e-12)
