"""``hamnav/Navigate-v0``: fly the true hexarotor of a scenario to its goal through an unknown
world, seeing it only through a LiDAR.

Observation (float64, shape ``(21 + lidar_beams * lidar_azimuths,)``): ``q`` (12: position in m
and the rows of ``R = world_from_body``), ``zeta`` (6: body velocity in m/s and rad/s), the goal
minus the position (3, m), then the LiDAR ranges in m (``lidar_beams`` elevations over the
scenario LiDAR's field of view times ``lidar_azimuths`` over a full turn, beam-major; rays
with no return read the LiDAR's range).

Action (in ``[-1, 1]``):

- ``action="reference"`` (3): the IDA-PBC controller (paper eq. stab_ctrl_law, on ``model``)
  tracks a reference position that the agent moves by ``action * max_step_m`` per step. With
  ``safety=True`` (the default) the reference moves only as the paper's reference governor
  allows: inside the local safe set ``|g' - g|^2 <= Delta E / (1 + eps)`` at the governor's rate
  ``k_g``, and a move whose safety margin ``Delta E`` would be negative is halved or held, with
  ``dbar`` from the current LiDAR scan (and the scenario's map bounds as walls).
- ``action="wrench"`` (6): the body wrench ``[f (N), tau (N m)]`` = ``action * [max_force_n]*3 +
  [max_torque_nm]*3`` plus gravity compensation, applied directly (no safety layer).

Reward: the decrease of the distance to the goal (m), ``+10`` on reaching it (within
``goal_tolerance_m``), ``-10`` on a collision (the robot's sphere touching an obstacle, checked at
every physics step). An episode terminates on reaching the goal or a collision and is truncated
at ``timeout_s`` of simulated time (default: the scenario's). ``info`` holds ``t_s``,
``status``, ``goal_distance_m``, ``min_clearance_m``, ``reference_m`` and ``held_steps`` (control
steps whose reference move the safety layer held), and for reference actions
``min_delta_e_m2`` (the least ``Delta E`` of the reference in force over the step).
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np

from .._core import NavigationEnvCore


class NavigateEnv(gym.Env):
    """The navigation task as a Gymnasium environment (see the module docs)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: Any = "forest",
        model: Any = None,
        action: str = "reference",
        safety: bool = True,
        action_period_s: float = 0.1,
        lidar_beams: int = 4,
        lidar_azimuths: int = 32,
        max_step_m: float = 0.5,
        max_force_n: float = 0.5,
        max_torque_nm: float = 0.005,
        goal_tolerance_m: float = 0.5,
        timeout_s: Optional[float] = None,
        render_mode: Optional[str] = None,
    ) -> None:
        self._core = NavigationEnvCore(
            scenario,
            model,
            action,
            safety,
            action_period_s,
            lidar_beams,
            lidar_azimuths,
            max_step_m,
            max_force_n,
            max_torque_nm,
            goal_tolerance_m,
            timeout_s,
        )
        n = self._core.observation_size
        rays = n - 21
        low = np.concatenate([np.full(21, -np.inf), np.zeros(rays)])
        high = np.concatenate([np.full(21, np.inf), np.full(rays, self._core.range_m)])
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float64)
        m = self._core.action_size
        self.action_space = gym.spaces.Box(low=-1.0, high=1.0, shape=(m,), dtype=np.float64)
        self.render_mode = render_mode

    @property
    def step_s(self) -> float:
        """Simulated seconds per step."""
        return self._core.step_s

    @property
    def goal_m(self) -> np.ndarray:
        """The goal position, m."""
        return np.asarray(self._core.goal_m)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        obs = self._core.reset(None if seed is None else int(seed) % (2**64))
        return obs, {"t_s": 0.0, "status": "running"}

    def step(self, action):
        obs, reward, terminated, truncated, info = self._core.step(np.asarray(action, dtype=np.float64))
        return obs, float(reward), bool(terminated), bool(truncated), info
