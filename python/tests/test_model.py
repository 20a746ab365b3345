"""Models: M^-1, B, U, the dynamics and rollouts, for the rigid body and a learned model."""

import numpy as np
import pytest

import hamnav
from conftest import random_states

G = 9.80665


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def test_rigid_body_terms():
    j = np.diag([2.0, 3.0, 4.0])
    body = hamnav.Model.rigid_body(1.5, j)
    assert body.kind == "rigid-body" and body.input_dim == 6 and body.num_params == 0
    q, _ = random_states(5)
    m_inv = body.inverse_mass(q)
    assert m_inv.shape == (5, 6, 6) and m_inv.dtype == np.float64
    expected = np.zeros((6, 6))
    expected[:3, :3] = np.eye(3) / 1.5
    expected[3:, 3:] = np.linalg.inv(j)
    np.testing.assert_allclose(m_inv, np.broadcast_to(expected, (5, 6, 6)), rtol=1e-15)
    np.testing.assert_array_equal(body.input_matrix(q), np.broadcast_to(np.eye(6), (5, 6, 6)))
    np.testing.assert_allclose(body.potential(q), 1.5 * G * q[:, 2], rtol=1e-15)
    # A single state gives unbatched shapes.
    assert body.inverse_mass(q[0]).shape == (6, 6)
    assert body.potential(q[0]).shape == ()


def test_rigid_body_dynamics_is_newton_euler():
    """zeta_dot = [R^T (-g e3) + f/m - w x v, J^-1 (tau - w x J w)] for the true body."""
    j = np.diag([2.0, 3.0, 4.0])
    m = 1.5
    body = hamnav.Model.rigid_body(m, j)
    q, zeta = random_states(7, seed=1)
    rng = np.random.default_rng(2)
    u = rng.normal(size=(7, 6))
    q_dot, zeta_dot = body.dynamics(q, zeta, u)
    assert q_dot.shape == (7, 12) and zeta_dot.shape == (7, 6)
    for i in range(7):
        r = q[i, 3:].reshape(3, 3)
        v, w = zeta[i, :3], zeta[i, 3:]
        np.testing.assert_allclose(q_dot[i, :3], r @ v, rtol=1e-12, atol=1e-12)
        # R' = R hat(w): the rows r_i of R move as the rows of R hat(w).
        np.testing.assert_allclose(q_dot[i, 3:].reshape(3, 3), r @ skew(w), rtol=1e-12, atol=1e-12)
        a = r.T @ np.array([0, 0, -G]) + u[i, :3] / m - np.cross(w, v)
        alpha = np.linalg.solve(j, u[i, 3:] - np.cross(w, j @ w))
        np.testing.assert_allclose(zeta_dot[i], np.concatenate([a, alpha]), rtol=1e-10, atol=1e-12)
    # One control for every state equals the same control repeated.
    _, zd1 = body.dynamics(q, zeta, u[0])
    _, zd2 = body.dynamics(q, zeta, np.repeat(u[:1], 7, axis=0))
    np.testing.assert_array_equal(zd1, zd2)


def test_dynamics_shape_errors():
    body = hamnav.Model.hexarotor()
    q, zeta = random_states(3)
    with pytest.raises(ValueError, match="`u`"):
        body.dynamics(q, zeta, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="`zeta` has 2 states"):
        body.dynamics(q, zeta[:2], np.zeros(6))
    with pytest.raises(ValueError, match="`q` has shape"):
        body.inverse_mass(np.zeros((3, 11)))


def test_rollout_free_fall_and_hover():
    body = hamnav.Model.hexarotor()
    m = 1.0 / body.inverse_mass(np.r_[np.zeros(3), np.eye(3).reshape(9)])[0, 0]
    q0 = np.r_[1.0, 2.0, 3.0, np.eye(3).reshape(9)]
    t = np.linspace(0.0, 1.0, 11)
    q, zeta = body.rollout(q0, np.zeros(6), t, np.zeros((10, 6)), method="rk4", substeps=4)
    assert q.shape == (11, 12) and zeta.shape == (11, 6)
    np.testing.assert_allclose(q[:, 2], 3.0 - 0.5 * G * t**2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(zeta[:, 2], -G * t, rtol=0, atol=1e-12)
    hover = np.tile([0, 0, m * G, 0, 0, 0], (10, 1))
    for method in ["rk4", "lie-rk4", "dormand-prince"]:
        q, zeta = body.rollout(q0, np.zeros(6), t, hover, method=method)
        np.testing.assert_allclose(q, np.tile(q0, (11, 1)), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="len\\(t\\) - 1"):
        body.rollout(q0, np.zeros(6), t, hover[:5])
    with pytest.raises(ValueError, match="method"):
        body.rollout(q0, np.zeros(6), t, hover, method="euler")
    with pytest.raises(hamnav.HamnavError, match="times_s"):
        body.rollout(q0, np.zeros(6), t[::-1].copy(), hover)


def test_learned_model_batches_match_single_states(trained):
    model, _, _ = trained
    assert model.kind == "neural" and model.input_dim == 6 and model.num_params > 0
    q, zeta = random_states(6, seed=4)
    u = np.random.default_rng(5).normal(scale=0.1, size=(6, 6))
    m_inv = model.inverse_mass(q)
    b = model.input_matrix(q)
    pot = model.potential(q)
    q_dot, zeta_dot = model.dynamics(q, zeta, u)
    for i in range(6):
        np.testing.assert_array_equal(model.inverse_mass(q[i]), m_inv[i])
        np.testing.assert_array_equal(model.input_matrix(q[i]), b[i])
        np.testing.assert_array_equal(model.potential(q[i]), pot[i])
        qd, zd = model.dynamics(q[i], zeta[i], u[i])
        np.testing.assert_array_equal(qd, q_dot[i])
        np.testing.assert_array_equal(zd, zeta_dot[i])
        # M^-1 is symmetric positive definite.
        np.testing.assert_allclose(m_inv[i], m_inv[i].T, rtol=1e-14, atol=0)
        assert np.all(np.linalg.eigvalsh(m_inv[i]) > 0)


def test_learned_model_is_translation_equivariant(trained):
    model, _, _ = trained
    q, zeta = random_states(4, seed=6)
    shifted = q.copy()
    shifted[:, :3] += [10.0, -5.0, 0.0]
    np.testing.assert_array_equal(model.inverse_mass(q), model.inverse_mass(shifted))
    np.testing.assert_array_equal(model.input_matrix(q), model.input_matrix(shifted))


def test_rollout_of_the_learned_model_matches_the_dynamics_for_a_short_step(trained):
    model, _, _ = trained
    q, zeta = random_states(1, seed=8, max_angle_rad=0.3)
    u = np.array([0, 0, 0.27, 0, 0, 0])
    h = 1e-4
    qs, zs = model.rollout(q[0], zeta[0], np.array([0.0, h, 2 * h]), np.tile(u, (2, 1)))
    qd, zd = model.dynamics(q[0], zeta[0], u)
    # Richardson: (4 (x(h) - x0) - (x(2h) - x0)) / 2h = x'(0) + O(h^2).
    np.testing.assert_allclose((4 * (zs[1] - zs[0]) - (zs[2] - zs[0])) / (2 * h), zd, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose((4 * (qs[1] - qs[0]) - (qs[2] - qs[0])) / (2 * h), qd, rtol=1e-6, atol=1e-9)


def test_config_and_tensors(trained):
    model, _, _ = trained
    cfg = model.config()
    assert cfg["inputs"] == 6 and cfg["angular_mass"]["kind"] == "learned"
    tensors = model.tensors()
    assert "angular_mass.0.weight" in tensors and "input_matrix.2.bias" in tensors
    assert tensors["angular_mass.0.weight"].shape == (8, 9)
    assert sum(v.size for v in tensors.values()) == model.num_params
    assert hamnav.Model.hexarotor().tensors() == {}
    assert hamnav.Model.hexarotor().config() is None


def test_load_missing_checkpoint_is_a_hamnav_error(tmp_path):
    with pytest.raises(hamnav.HamnavError):
        hamnav.Model.load(tmp_path)
