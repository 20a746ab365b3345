"""Read hamnav's safetensors weights into a PyTorch module of the same shape.

hamnav's checkpoint (``runs/train/<set>/model.safetensors``, named by ``checkpoint.json``'s
``files``) stores each network as PyTorch ``nn.Linear`` tensors: ``<net>.<layer>.weight`` of
shape (out, in) and ``<net>.<layer>.bias`` (out,), tanh between layers, the input the nine
entries of R (``q[3:12]``). A learned mass block is ``scale (L L^T + eps I)`` with the six
outputs filling L as (0,0), (1,1), (2,2), (1,0), (2,0), (2,1).

Usage: ``python examples/torch_weights.py [RUN_DIR]`` (default ``runs/train``). Needs ``torch``
(and ``safetensors``); without torch it checks the NumPy reference (``hamnav.interop``) only.
"""

import json
import pathlib
import sys

import numpy as np

import hamnav
from hamnav.interop import TRIL, inverse_mass_from_tensors, read_safetensors

run = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "runs/train")
meta = json.loads((run / "checkpoint.json").read_text())
tensors = read_safetensors(run / meta["files"] / "model.safetensors")
model = hamnav.Model.load(run)
config = model.config()
q = np.zeros((4, 12))
q[:, 3:] = np.eye(3).reshape(9)
# Error relative to the matrix's size, not entry by entry: off-diagonal entries are sums with
# cancellation, where Rust's release build (fused multiply-adds) and NumPy differ by ~1e-13.
expected = model.inverse_mass(q)
np.testing.assert_allclose(inverse_mass_from_tensors(tensors, config, q), expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
print("NumPy reference of the weights matches hamnav's M^-1(q)")

try:
    import torch
    from torch import nn
except ImportError:
    print("torch is not installed: skipping the PyTorch module")
    sys.exit(0)


class Mlp(nn.Module):
    """A tanh MLP whose state_dict keys are ``<layer>.weight`` / ``<layer>.bias``."""

    def __init__(self, sizes):
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(a, b, dtype=torch.float64) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x):
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i + 1 < len(self.layers):
                x = torch.tanh(x)
        return x


def sizes_of(name):
    layers = sorted({int(k.split(".")[1]) for k in tensors if k.startswith(name + ".")})
    return [tensors[f"{name}.0.weight"].shape[1]] + [tensors[f"{name}.{l}.weight"].shape[0] for l in layers]


class HamnavMass(nn.Module):
    """The learned angular block of M^-1(q) as a torch module."""

    def __init__(self, scale, eps):
        super().__init__()
        self.net = Mlp(sizes_of("angular_mass"))
        self.scale, self.eps = scale, eps

    def forward(self, q):
        o = self.net(q[:, 3:12])
        lower = torch.zeros(q.shape[0], 3, 3, dtype=q.dtype)
        for k, (i, j) in enumerate(TRIL):
            lower[:, i, j] = o[:, k]
        return self.scale * (lower @ lower.transpose(1, 2) + self.eps * torch.eye(3, dtype=q.dtype))


cfg = config["angular_mass"]
module = HamnavMass(cfg.get("scale", 1.0), cfg.get("epsilon", 0.01))
state = {f"net.layers.{k.split('.', 1)[1]}": torch.from_numpy(v) for k, v in tensors.items() if k.startswith("angular_mass.")}
module.load_state_dict(state)
with torch.no_grad():
    j_inv = module(torch.from_numpy(q)).numpy()
expected_j_inv = model.inverse_mass(q)[:, 3:, 3:]
np.testing.assert_allclose(j_inv, expected_j_inv, rtol=1e-12, atol=1e-12 * np.abs(expected_j_inv).max())
print("PyTorch module matches hamnav's learned J^-1(q)")
