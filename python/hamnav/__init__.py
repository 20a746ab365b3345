"""hamnav: safe navigation with learned SE(3) Hamiltonian dynamics, from Python.

NumPy arrays in and out (float64). States use ``q = [p (m), r1, r2, r3]`` (12; ``r_i`` the rows
of ``R = world_from_body``) and ``zeta = [v (m/s), w (rad/s)]`` (6, body frame).

- Data: :class:`Dataset` (``from_arrays``, ``read``/``write`` MCAP, ``import_logs`` CSV/NPY/NPZ),
  :func:`generate_data` (the paper's PID flights).
- Learning: :func:`train` (config as TOML text or dict, progress callback, Ctrl-C),
  :class:`Model` (``load``, ``inverse_mass``, ``input_matrix``, ``potential``, ``dynamics``,
  ``rollout``, ``tensors``).
- Control: :class:`Controller` (IDA-PBC: ``u``, wrench, ``H_d``, ``Delta E``).
- Navigation: :func:`navigate` (summary dict and trajectory arrays; ``method`` = "governor",
  "direct" or "cbf-qp"), :func:`scenario_config`.
- Gymnasium: ``hamnav.envs.NavigateEnv``, registered as ``hamnav/Navigate-v0``.
"""

from __future__ import annotations

from ._core import (
    Controller,
    Dataset,
    HamnavError,
    Model,
    __version__,
    config_dir,
    config_text,
    generate_data,
    navigate,
    scenario_config,
    train,
)

__all__ = [
    "Controller",
    "Dataset",
    "HamnavError",
    "Model",
    "__version__",
    "config_dir",
    "config_text",
    "generate_data",
    "navigate",
    "scenario_config",
    "train",
]


def _register_envs() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is optional (pip install hamnav[gym])
        return
    if "hamnav/Navigate-v0" not in gymnasium.registry:
        gymnasium.register(id="hamnav/Navigate-v0", entry_point="hamnav.envs:NavigateEnv")


_register_envs()
