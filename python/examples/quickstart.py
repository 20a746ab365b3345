# %% [markdown]
# # hamnav quickstart: learn the hexarotor from arrays, then fly the forest
#
# Run as a script (`python examples/quickstart.py`) or cell by cell (`# %%`) in an editor
# that reads them. It simulates the paper's 18 PID flights, turns them into plain NumPy arrays
# (as you would have from your own logs), builds a hamnav dataset from the arrays, trains the
# default model (`config_text("train.toml")`: 200 Adam iterations, then Levenberg-Marquardt),
# and flies the forest of the paper's Fig. 4 with the learned model and the reference governor.

# %%
import time

import numpy as np

import hamnav

t0 = time.perf_counter()
train_ds, test_ds = hamnav.generate_data()  # the paper's PID flights (generate-data.toml)
print(f"generated {len(train_ds)} + {len(test_ds)} windows in {time.perf_counter() - t0:.1f} s")

# %% [markdown]
# Plain arrays, one row per window: t (W, N+1) s, q (W, N+1, 12) world coordinates
# [p, rows of R], zeta (W, N+1, 6) body velocities, u (W, 6) the held body wrench.

# %%
def arrays(ds):
    q = ds.q.copy()
    q[:, :, :3] += ds.position_offset_m[:, None, :]  # world positions, as a log has them
    return dict(t=ds.t, q=q, zeta=ds.zeta, u=ds.u, flight=ds.flight, index=ds.index)


train = hamnav.Dataset.from_arrays(**arrays(train_ds))
test = hamnav.Dataset.from_arrays(**arrays(test_ds))
assert train == train_ds and test == test_ds

# %%
t1 = time.perf_counter()
last = [0.0]


def progress(iteration, total, train_loss, test_loss):
    if time.perf_counter() - last[0] > 2.0 or iteration == total:
        last[0] = time.perf_counter()
        print(f"  iteration {iteration}/{total}: train loss {train_loss:.3e}")


model, history = hamnav.train(hamnav.config_text("train.toml"), train, test, progress=progress)
train_s = time.perf_counter() - t1
print(f"trained {model.num_params} parameters in {train_s:.1f} s, final train loss {history['train_loss'][-1]:.2e}")

# %% [markdown]
# The learned inverse inertia against the truth (up to the scale the data cannot fix).

# %%
truth = hamnav.Model.hexarotor()
q_level = np.r_[0.0, 0.0, 1.0, np.eye(3).reshape(9)]
learned_j_inv = model.inverse_mass(q_level)[3:, 3:]
true_j_inv = truth.inverse_mass(q_level)[3:, 3:]
print("J^-1 learned / true (diagonal):", np.round(np.diag(learned_j_inv) / np.diag(true_j_inv), 4))

# %%
t2 = time.perf_counter()
summary, traj = hamnav.navigate("forest", model=model, method="governor")
fly_s = time.perf_counter() - t2
print(
    f"{summary['status']}: {summary['path_length_m']:.1f} m in {summary['sim_time_s']:.1f} s simulated, "
    f"least clearance {summary['min_clearance_m']:.3f} m, least Delta E {summary['min_delta_e']:.4f} m^2 "
    f"({fly_s:.1f} s wall)"
)
print(f"total {time.perf_counter() - t0:.1f} s (training {train_s:.1f} s, flight {fly_s:.1f} s)")

# %% [markdown]
# `traj` holds one row per control step: e.g. the top view is
# `plt.plot(traj["position_m"][:, 0], traj["position_m"][:, 1])`.
