"""Interop with the authors' SE3HamDL code (PyTorch) and other array tools.

- :func:`from_se3hamdl` / :func:`to_se3hamdl`: the ``(flights, samples, windows, channels)``
  array layout of SE3HamDL-style datasets to and from a :class:`hamnav.Dataset`.
- :func:`mlp_forward` and :func:`inverse_mass_from_tensors`: the learned model's networks
  evaluated from its tensors (``Model.tensors()`` or ``model.safetensors`` read with the
  ``safetensors`` package), in NumPy: the reference a PyTorch module of the same shape
  reproduces (``examples/torch_weights.py``).

Channel layout of the SE3HamDL-style arrays (per sample): ``[p (3, m), R (9, row-major, the
rows r1, r2, r3 of world_from_body), v (3, m/s), w (3, rad/s, body frame), u (m)]``; ``v`` is in
the body frame unless ``velocity_frame="world"``. Axis 1 indexes the ``N + 1`` samples of a
window (the control is held over the window), axis 2 the windows of a flight.
"""

from __future__ import annotations

from typing import Dict, Mapping, Optional

import numpy as np

from ._core import Dataset

#: The order of the six outputs of a mass network as entries (i, j) of the lower-triangular L.
TRIL = [(0, 0), (1, 1), (2, 2), (1, 0), (2, 0), (2, 1)]


def from_se3hamdl(
    data: np.ndarray,
    dt_s: float,
    input_dim: int,
    velocity_frame: str = "body",
    window_period_s: Optional[float] = None,
) -> Dataset:
    """A hamnav dataset from an SE3HamDL-style array.

    data: (F, N + 1, W, 18 + m) float array, flights x samples x windows x channels.
    dt_s: the sample period, s. input_dim: m. velocity_frame: "body" or "world" (the frame of
    ``v``; ``w`` is always body). window_period_s: the time between window starts (default
    ``N * dt_s``: consecutive windows share their boundary sample).
    """
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 4 or data.shape[3] != 18 + input_dim:
        raise ValueError(f"data has shape {data.shape}, expected (F, N + 1, W, {18 + input_dim})")
    f, n1, w, _ = data.shape
    period = (n1 - 1) * dt_s if window_period_s is None else window_period_s
    x = np.transpose(data, (0, 2, 1, 3)).reshape(f * w, n1, -1)  # (F W, N + 1, channels)
    q = np.ascontiguousarray(x[:, :, :12])
    zeta = np.ascontiguousarray(x[:, :, 12:18])
    if velocity_frame == "world":
        r = q[:, :, 3:12].reshape(f * w, n1, 3, 3)
        zeta[:, :, :3] = np.einsum("wkji,wkj->wki", r, zeta[:, :, :3])
    elif velocity_frame != "body":
        raise ValueError(f"velocity_frame = {velocity_frame!r}: expected 'body' or 'world'")
    u = x[:, 0, 18:]
    if not np.allclose(x[:, :, 18:], u[:, None, :], rtol=0, atol=1e-12 * max(1.0, np.abs(u).max())):
        raise ValueError("the control must be constant within each window (axis 1)")
    flight = np.repeat(np.arange(f), w)
    index = np.tile(np.arange(w), f)
    t = index[:, None] * period + np.arange(n1)[None, :] * dt_s
    return Dataset.from_arrays(t, q, zeta, np.ascontiguousarray(u), flight=flight, index=index)


def to_se3hamdl(dataset: Dataset) -> np.ndarray:
    """The dataset as an SE3HamDL-style (F, N + 1, W, 18 + m) array (world positions, body
    velocities); every flight must have the same number of windows."""
    flights = np.asarray(dataset.flight)
    ids, counts = np.unique(flights, return_counts=True)
    if len(set(counts.tolist())) != 1:
        raise ValueError(f"flights have different numbers of windows: {dict(zip(ids.tolist(), counts.tolist()))}")
    q = dataset.q.copy()
    q[:, :, :3] += dataset.position_offset_m[:, None, :]
    u = np.repeat(dataset.u[:, None, :], dataset.steps + 1, axis=1)
    x = np.concatenate([q, dataset.zeta, u], axis=2)  # (F W, N + 1, channels), sorted by flight
    f, w = len(ids), counts[0]
    return np.ascontiguousarray(x.reshape(f, w, dataset.steps + 1, -1).transpose(0, 2, 1, 3))


def mlp_forward(tensors: Mapping[str, np.ndarray], name: str, x: np.ndarray) -> np.ndarray:
    """The tanh MLP ``name`` (tensors ``name.{l}.weight`` (out, in) and ``name.{l}.bias``) on
    inputs x (B, in): tanh after every layer but the last."""
    layers = sorted({int(k.split(".")[1]) for k in tensors if k.startswith(name + ".")})
    h = np.asarray(x, dtype=np.float64)
    for l in layers:
        h = h @ tensors[f"{name}.{l}.weight"].T + tensors[f"{name}.{l}.bias"]
        if l != layers[-1]:
            h = np.tanh(h)
    return h


def inverse_mass_from_tensors(tensors: Mapping[str, np.ndarray], model_config: Mapping, q: np.ndarray) -> np.ndarray:
    """M^-1(q) (B, 6, 6) from the tensors and the ``[model]`` config (``Model.config()``):
    each learned block is ``scale (L L^T + eps I)`` with L from its network of the nine entries
    of R (``q[:, 3:12]``); a known-mass block is ``I / mass_kg``."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    out = np.zeros((q.shape[0], 6, 6))
    for b, key in enumerate(["linear_mass", "angular_mass"]):
        cfg = model_config[key]
        if cfg["kind"] == "known-mass":
            out[:, 3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = np.eye(3) / cfg["mass_kg"]
        elif cfg["kind"] == "known-inertia":
            out[:, 3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = np.linalg.inv(np.asarray(cfg["inertia_kg_m2"]))
        else:
            o = mlp_forward(tensors, key, q[:, 3:12])
            lower = np.zeros((q.shape[0], 3, 3))
            for k, (i, j) in enumerate(TRIL):
                lower[:, i, j] = o[:, k]
            block = lower @ lower.transpose(0, 2, 1) + cfg.get("epsilon", 0.01) * np.eye(3)
            out[:, 3 * b : 3 * b + 3, 3 * b : 3 * b + 3] = cfg.get("scale", 1.0) * block
    return out


def read_safetensors(path) -> Dict[str, np.ndarray]:
    """The tensors of a checkpoint's ``model.safetensors`` as float64 arrays (needs the
    ``safetensors`` package)."""
    from safetensors.numpy import load_file

    return {k: np.asarray(v, dtype=np.float64) for k, v in load_file(str(path)).items()}
