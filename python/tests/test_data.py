"""Datasets: arrays in and out, MCAP round trips, log import, errors."""

import numpy as np
import pytest

import hamnav
from conftest import random_states


def drifting_windows(w=3, n=4, m=6, dt=0.01):
    """Windows of a body drifting at constant velocity: t (w, n+1), q, zeta, u."""
    q0, zeta0 = random_states(w, seed=3)
    t = np.zeros((w, n + 1))
    q = np.zeros((w, n + 1, 12))
    zeta = np.zeros((w, n + 1, 6))
    for i in range(w):
        zeta0[i, 3:] = 0.0
        r = q0[i, 3:].reshape(3, 3)
        for k in range(n + 1):
            t[i, k] = 0.1 * i + dt * k
            q[i, k, :3] = q0[i, :3] + r @ zeta0[i, :3] * dt * k
            q[i, k, 3:] = q0[i, 3:]
            zeta[i, k] = zeta0[i]
    u = np.arange(w * m, dtype=float).reshape(w, m)
    return t, q, zeta, u


def test_from_arrays_shifts_positions_and_keeps_everything():
    t, q, zeta, u = drifting_windows()
    ds = hamnav.Dataset.from_arrays(t, q, zeta, u, flight=[0, 0, 1], index=[0, 1, 0])
    assert len(ds) == 3 and ds.steps == 4 and ds.input_dim == 6
    np.testing.assert_array_equal(ds.t, t)
    np.testing.assert_array_equal(ds.zeta, zeta)
    np.testing.assert_array_equal(ds.u, u)
    np.testing.assert_array_equal(ds.position_offset_m, q[:, 0, :3])
    np.testing.assert_allclose(ds.q[:, :, :3] + ds.position_offset_m[:, None, :], q[:, :, :3], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ds.q[:, 0, :3], 0.0)
    np.testing.assert_array_equal(ds.q[:, :, 3:], q[:, :, 3:])
    assert ds.flight == [0, 0, 1] and ds.index == [0, 1, 0]
    assert "windows=3" in repr(ds)


def test_write_read_round_trip_is_exact(tmp_path):
    ds = hamnav.Dataset.from_arrays(*drifting_windows())
    path = tmp_path / "d.mcap"
    ds.write(path, robot="box", split="test", seed=5, extra={"note": "x"})
    back = hamnav.Dataset.read(path)
    assert back == ds
    np.testing.assert_array_equal(back.q, ds.q)
    meta = hamnav.Dataset.read_metadata(str(path))
    assert meta["robot"] == "box" and meta["split"] == "test" and meta["seed"] == 5
    assert meta["extra"]["note"] == "x"


def test_shape_errors_name_the_argument():
    t, q, zeta, u = drifting_windows()
    with pytest.raises(ValueError, match="`q` has shape"):
        hamnav.Dataset.from_arrays(t, q[:, :, :11], zeta, u)
    with pytest.raises(ValueError, match="`u` has shape"):
        hamnav.Dataset.from_arrays(t, q, zeta, u[:2])
    with pytest.raises(ValueError, match="`flight` has 2 entries"):
        hamnav.Dataset.from_arrays(t, q, zeta, u, flight=[0, 1])


def test_invalid_rotation_is_a_hamnav_error_with_the_rust_message():
    t, q, zeta, u = drifting_windows()
    q[1, 2, 3] += 0.5  # R is no longer a rotation
    with pytest.raises(hamnav.HamnavError, match="window"):
        hamnav.Dataset.from_arrays(t, q, zeta, u)


def test_read_missing_file_is_a_hamnav_error(tmp_path):
    with pytest.raises(hamnav.HamnavError, match="nope.mcap"):
        hamnav.Dataset.read(tmp_path / "nope.mcap")


def write_log_csv(path, t, q, zeta, u_per_sample):
    cols = ["t", "px", "py", "pz", "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33",
            "vx", "vy", "vz", "wx", "wy", "wz"] + [f"u{j}" for j in range(u_per_sample.shape[1])]
    rows = np.concatenate([t[:, None], q, zeta, u_per_sample], axis=1)
    with open(path, "w") as f:
        f.write(",".join(cols) + "\n")
        for r in rows:
            f.write(",".join(repr(float(x)) for x in r) + "\n")
    return cols, rows


def one_flight_log(holds=3, n=4, dt=0.01):
    """One flight as per-sample arrays with the control held for n samples at a time."""
    t, q, zeta, u = drifting_windows(w=1, n=holds * n, dt=dt)
    u_rows = np.repeat(np.arange(holds * 6, dtype=float).reshape(holds, 6), n, axis=0)
    u_rows = np.concatenate([u_rows, u_rows[-1:]], axis=0)  # the last sample keeps the last hold
    return t[0], q[0], zeta[0], u_rows


def test_import_csv_and_npz_give_the_same_windows(tmp_path):
    t, q, zeta, u_rows = one_flight_log()
    write_log_csv(tmp_path / "log.csv", t, q, zeta, u_rows)
    from_csv, report = hamnav.Dataset.import_logs([tmp_path / "log.csv"], windowing="fixed", steps=4)
    assert report["flights"] == 1 and report["windows"] == 3 and report["input_dim"] == 6
    assert from_csv.steps == 4
    np.testing.assert_array_equal(from_csv.u, u_rows[[0, 4, 8]])
    for k, start in enumerate([0, 4, 8]):
        np.testing.assert_allclose(from_csv.t[k], t[start:start + 5], rtol=0, atol=1e-15)
        np.testing.assert_allclose(from_csv.q[k, :, :3] + from_csv.position_offset_m[k], q[start:start + 5, :3], atol=1e-12)
    np.savez(tmp_path / "log.npz", t=t, p=q[:, :3], R=q[:, 3:].reshape(-1, 3, 3), v=zeta[:, :3], w=zeta[:, 3:], u=u_rows)
    from_npz, _ = hamnav.Dataset.import_logs([tmp_path / "log.npz"], windowing="fixed", steps=4)
    np.testing.assert_allclose(from_npz.q, from_csv.q, atol=1e-12)
    np.testing.assert_array_equal(from_npz.u, from_csv.u)
    # NPY: one 2-D array in the default column order (t, p, R, v, w, then u0, u1, ...).
    np.save(tmp_path / "log.npy", np.concatenate([t[:, None], q, zeta, u_rows], axis=1))
    from_npy, _ = hamnav.Dataset.import_logs([tmp_path / "log.npy"], windowing="fixed", steps=4)
    assert from_npy == from_csv


def test_import_errors_name_the_file(tmp_path):
    (tmp_path / "bad.csv").write_text("t,px\n0,1\n")
    with pytest.raises(hamnav.HamnavError, match="bad.csv"):
        hamnav.Dataset.import_logs([tmp_path / "bad.csv"])
    with pytest.raises(ValueError, match="windowing"):
        hamnav.Dataset.import_logs([tmp_path / "bad.csv"], windowing="sliding")


def test_generate_data_is_deterministic_for_a_seed():
    from conftest import small_generate_config

    a, _ = hamnav.generate_data(small_generate_config(flights=2, seed=3))
    b, _ = hamnav.generate_data(small_generate_config(flights=2, seed=3))
    c, _ = hamnav.generate_data(small_generate_config(flights=2, seed=4))
    assert a == b and not (a == c)
    assert len(a) == 2 * 6 and a.steps == 5 and a.input_dim == 6
