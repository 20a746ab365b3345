"""The IDA-PBC controller: the wrench, H_d and Delta E on the true and a learned model."""

import numpy as np
import pytest

import hamnav
from conftest import random_states

G = 9.80665


def test_at_the_reference_the_controller_holds_gravity(hexarotor):
    c = hamnav.Controller(hexarotor)
    m = 1.0 / hexarotor.inverse_mass(np.r_[np.zeros(3), np.eye(3).reshape(9)])[0, 0]
    q = np.r_[1.0, 2.0, 3.0, np.eye(3).reshape(9)]
    out = c.compute(q, np.zeros(6), [1.0, 2.0, 3.0], np.eye(3), obstacle_distance_m=2.0)
    np.testing.assert_allclose(out["u"], [0, 0, m * G, 0, 0, 0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(out["wrench"], out["u"], rtol=1e-12, atol=1e-15)  # B = I
    assert out["desired_hamiltonian_j"] == pytest.approx(0.0, abs=1e-15)
    assert out["delta_e_m2"] == pytest.approx(4.0, rel=1e-12)


def test_position_error_energy_and_margin(hexarotor):
    c = hamnav.Controller(hexarotor)
    k_p = c.k_p
    assert k_p == pytest.approx(0.25)
    q = np.r_[0.3, 0.0, 0.4, np.eye(3).reshape(9)]
    out = c.compute(q, np.zeros(6), [0.0, 0.0, 0.0], obstacle_distance_m=1.0)
    # At rest with the attitude right, H_d = k_p |p - p*|^2 / 2.
    assert out["desired_hamiltonian_j"] == pytest.approx(0.5 * k_p * 0.25, rel=1e-12)
    assert out["delta_e_m2"] == pytest.approx(1.0 - 0.25, rel=1e-12)
    assert out["energy_radius_m"] == pytest.approx(0.5, rel=1e-12)
    np.testing.assert_allclose(out["position_error_m"], [0.3, 0.0, 0.4], rtol=1e-12)
    # The restoring force points back to the reference.
    assert out["u"][0] < 0


def test_gains_from_a_dict_and_batches(hexarotor):
    c = hamnav.Controller(hexarotor, gains={"gains": {"k_p": 1.0}})
    assert c.k_p == 1.0
    q, zeta = random_states(4, seed=2, max_angle_rad=0.3)
    batch = c.compute_batch(q, zeta, [0.0, 0.0, 1.0], obstacle_distance_m=[1.0, 2.0, 3.0, 4.0])
    assert batch["u"].shape == (4, 6) and batch["delta_e_m2"].shape == (4,)
    for i in range(4):
        one = c.compute(q[i], zeta[i], [0.0, 0.0, 1.0], obstacle_distance_m=float(i + 1))
        np.testing.assert_array_equal(batch["u"][i], one["u"])
        assert batch["desired_hamiltonian_j"][i] == one["desired_hamiltonian_j"]
        assert batch["delta_e_m2"][i] == one["delta_e_m2"]
    with pytest.raises(hamnav.HamnavError, match="k_p"):
        hamnav.Controller(hexarotor, gains={"gains": {"k_p": -1.0}})


def test_learned_model_controller(trained):
    model, _, _ = trained
    # A dozen Adam iterations leave B(q) far from the truth and badly conditioned: allow it.
    c = hamnav.Controller(model, gains={"input_matrix": {"max_condition_number": 1e12}})
    q, zeta = random_states(1, seed=3, max_angle_rad=0.2)
    out = c.compute(q[0], zeta[0], q[0, :3] + [0.1, 0, 0], obstacle_distance_m=1.0)
    assert out["u"].shape == (6,) and np.all(np.isfinite(out["u"]))
    # B u matches the desired wrench for the learned (invertible) B, to the rounding its
    # condition number allows.
    b = model.input_matrix(q[0])
    scale = np.linalg.norm(out["wrench"])
    tol = out["input_condition_number"] * 1e-15 * scale
    np.testing.assert_allclose(b @ out["u"], out["wrench"], rtol=0, atol=tol)
    assert out["matching_residual"] <= tol
    assert out["delta_e_m2"] == pytest.approx(1.0 - 2 * out["desired_hamiltonian_j"] / c.k_p, rel=1e-12)
    with pytest.raises(hamnav.HamnavError, match="condition number"):
        hamnav.Controller(model).compute(q[0], zeta[0], q[0, :3], obstacle_distance_m=1.0)
