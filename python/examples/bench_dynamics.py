"""The learned model's dynamics on 10,000 states: the Python call (NumPy in and out) against the
same loop timed inside Rust (no NumPy), best of 5 each.

Usage: ``python examples/bench_dynamics.py [RUN_DIR]`` (default: trains a small model first).
"""

import sys
import time

import numpy as np

import hamnav

if len(sys.argv) > 1:
    model = hamnav.Model.load(sys.argv[1])
else:
    train, test = hamnav.generate_data()
    model, _ = hamnav.train(hamnav.config_text("train.toml").replace("iterations = 200", "iterations = 5", 1), train, test)

n = 10_000
rng = np.random.default_rng(0)
q = np.zeros((n, 12))
q[:, :3] = rng.uniform(-5, 5, (n, 3))
angles = rng.uniform(-0.5, 0.5, n)
c, s = np.cos(angles), np.sin(angles)
q[:, 3:] = np.stack([c, -s, np.zeros(n), s, c, np.zeros(n), np.zeros(n), np.zeros(n), np.ones(n)], axis=1)
zeta = rng.normal(scale=0.5, size=(n, 6))
u = np.tile([0.0, 0.0, 0.27, 0.0, 0.0, 0.0], (n, 1))

python_s = np.inf
for _ in range(5):
    t = time.perf_counter()
    model.dynamics(q, zeta, u)
    python_s = min(python_s, time.perf_counter() - t)
rust_s = hamnav._core._dynamics_seconds_rust(model, q, zeta, u, 5)
print(f"{n} states: Python {python_s * 1e3:.2f} ms, Rust {rust_s * 1e3:.2f} ms, ratio {python_s / rust_s:.2f}")
