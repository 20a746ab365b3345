"""Load SE3HamDL-style arrays into a hamnav dataset.

The authors' SE3HamDL code keeps its datasets as arrays laid out as
``(flights, samples, windows, channels)``: axis 1 indexes the N + 1 samples of a window held
under one control, axis 2 the windows of a flight, and the channels of a sample are
``[p (3), R (9, row-major), v (3), w (3), u (m)]`` (see ``hamnav.interop``; pass
``velocity_frame="world"`` when ``v`` is in the world frame, and re-order the channels first if
your arrays differ).

Usage: ``python examples/se3hamdl_arrays.py [ARRAY.npy DT_S INPUT_DIM] [OUT.mcap]``. With no
array it makes one from the paper's simulated PID flights, converts it back, and checks that
nothing changed.
"""

import sys

import numpy as np

import hamnav
from hamnav.interop import from_se3hamdl, to_se3hamdl

if len(sys.argv) >= 4:
    data = np.load(sys.argv[1])
    dt_s, input_dim = float(sys.argv[2]), int(sys.argv[3])
    out = sys.argv[4] if len(sys.argv) > 4 else "se3hamdl.mcap"
else:
    train, _ = hamnav.generate_data()
    data = to_se3hamdl(train)
    dt_s, input_dim, out = 1.0 / 120.0, train.input_dim, "se3hamdl.mcap"

print("array", data.shape, "(flights, samples, windows, channels)")
dataset = from_se3hamdl(data, dt_s=dt_s, input_dim=input_dim)
print(dataset)
dataset.write(out, robot="hexarotor", split="train", source="SE3HamDL-style arrays")
assert hamnav.Dataset.read(out) == dataset
if len(sys.argv) < 4:
    np.testing.assert_allclose(to_se3hamdl(dataset), data, rtol=0, atol=1e-12)
print("wrote", out)
