"""Type stubs of the ``hamnav._core`` extension (see each docstring for shapes and units)."""

import pathlib
from os import PathLike
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
F64 = npt.NDArray[np.float64]
Config = Union[str, Mapping[str, Any]]
Path = Union[str, PathLike]

class HamnavError(Exception):
    """An error of the hamnav library (bad input); the message is the Rust error's."""

class Dataset:
    """Windows of N + 1 samples under one constant control each."""

    @staticmethod
    def from_arrays(
        t: ArrayLike,
        q: ArrayLike,
        zeta: ArrayLike,
        u: ArrayLike,
        flight: Optional[ArrayLike] = None,
        index: Optional[ArrayLike] = None,
    ) -> Dataset:
        """t (W, N + 1) s; q (W, N + 1, 12) world coordinates; zeta (W, N + 1, 6) body
        velocities; u (W, m); flight, index (W,) optional."""
    @staticmethod
    def read(path: Path) -> Dataset: ...
    @staticmethod
    def read_metadata(path: Path) -> Dict[str, Any]: ...
    def write(
        self,
        path: Path,
        robot: str = "hexarotor",
        split: str = "train",
        source: str = "python",
        seed: Optional[int] = None,
        config: str = "",
        extra: Optional[Mapping[str, str]] = None,
    ) -> None: ...
    @staticmethod
    def import_logs(
        paths: Sequence[Path],
        format: Optional[str] = None,
        windowing: str = "holds",
        steps: Optional[int] = None,
        velocity_frame: str = "body",
        columns: Optional[Sequence[str]] = None,
        rotation_tolerance: float = 1e-6,
        control_tolerance: float = 1e-9,
        expected_input_dim: Optional[int] = None,
        control_timing: str = "applies-from-sample",
    ) -> Tuple[Dataset, Dict[str, Any]]: ...
    def __len__(self) -> int: ...
    def __eq__(self, other: object) -> bool: ...
    @property
    def steps(self) -> int: ...
    @property
    def input_dim(self) -> int: ...
    @property
    def t(self) -> F64:
        """(W, N + 1) s."""
    @property
    def q(self) -> F64:
        """(W, N + 1, 12), positions shifted to start at 0 per window."""
    @property
    def zeta(self) -> F64:
        """(W, N + 1, 6) m/s, rad/s."""
    @property
    def u(self) -> F64:
        """(W, m)."""
    @property
    def position_offset_m(self) -> F64:
        """(W, 3) m."""
    @property
    def flight(self) -> List[int]: ...
    @property
    def index(self) -> List[int]: ...

class Model:
    """A learned (neural) or true (rigid-body) SE(3) Hamiltonian model."""

    @staticmethod
    def load(path: Path) -> Model: ...
    @staticmethod
    def rigid_body(mass_kg: float, inertia_kg_m2: ArrayLike, gravity_m_s2: float = 9.80665) -> Model: ...
    @staticmethod
    def hexarotor(urdf: Optional[Path] = None) -> Model: ...
    @property
    def kind(self) -> str:
        """"neural" or "rigid-body"."""
    @property
    def input_dim(self) -> int: ...
    @property
    def num_params(self) -> int: ...
    def config(self) -> Optional[Dict[str, Any]]: ...
    def tensors(self) -> Dict[str, F64]: ...
    def inverse_mass(self, q: ArrayLike) -> F64:
        """q (B, 12) -> (B, 6, 6); q (12,) -> (6, 6)."""
    def input_matrix(self, q: ArrayLike) -> F64:
        """q (B, 12) -> (B, 6, m)."""
    def potential(self, q: ArrayLike) -> F64:
        """q (B, 12) -> (B,) J."""
    def dynamics(self, q: ArrayLike, zeta: ArrayLike, u: ArrayLike) -> Tuple[F64, F64]:
        """(q (B, 12), zeta (B, 6), u (B, m) or (m,)) -> (q_dot (B, 12), zeta_dot (B, 6))."""
    def rollout(
        self,
        q0: ArrayLike,
        zeta0: ArrayLike,
        t: ArrayLike,
        u: ArrayLike,
        method: str = "rk4",
        substeps: int = 1,
        rtol: float = 1e-9,
        atol: float = 1e-12,
    ) -> Tuple[F64, F64]:
        """q0 (12,), zeta0 (6,), t (K,) s, u (K - 1, m) -> (q (K, 12), zeta (K, 6))."""

class Controller:
    """The IDA-PBC controller on a model."""

    def __init__(self, model: Model, gains: Optional[Config] = None) -> None: ...
    @property
    def k_p(self) -> float: ...
    def compute(
        self,
        q: ArrayLike,
        zeta: ArrayLike,
        reference_position_m: ArrayLike,
        reference_rotation: Optional[ArrayLike] = None,
        obstacle_distance_m: float = ...,
    ) -> Dict[str, Any]:
        """Keys: u, wrench, desired_hamiltonian_j, delta_e_m2, energy_radius_m, ..."""
    def compute_batch(
        self,
        q: ArrayLike,
        zeta: ArrayLike,
        reference_position_m: ArrayLike,
        reference_rotation: Optional[ArrayLike] = None,
        obstacle_distance_m: Optional[ArrayLike] = None,
    ) -> Dict[str, F64]: ...

class NavigationEnvCore:
    def __init__(
        self,
        scenario: Any,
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
    ) -> None: ...
    observation_size: int
    action_size: int
    range_m: float
    goal_m: Tuple[float, float, float]
    step_s: float
    position_m: Tuple[float, float, float]
    true_distance_m: float
    robot_radius_m: float
    model_input_dim: int
    def reset(self, seed: Optional[int] = None) -> F64: ...
    def step(self, action: ArrayLike) -> Tuple[F64, float, bool, bool, Dict[str, Any]]: ...

def train(
    config: Config,
    train: Dataset,
    test: Dataset,
    progress: Optional[Callable[[int, int, float, Optional[float]], Any]] = None,
    out: Optional[Path] = None,
) -> Tuple[Model, Dict[str, Any]]: ...
def generate_data(config: Optional[Config] = None, seed: Optional[int] = None) -> Tuple[Dataset, Dataset]: ...
def navigate(
    scenario: Union[str, Path, Mapping[str, Any]],
    model: Union[None, str, Path, Model] = None,
    method: str = "governor",
    out: Optional[Path] = None,
    no_log: bool = True,
    base_dir: Optional[Path] = None,
) -> Tuple[Dict[str, Any], Dict[str, Any]]: ...
def scenario_config(name: str) -> Dict[str, Any]: ...
def config_dir() -> "pathlib.Path": ...
def config_text(name: str) -> str: ...
def _dynamics_seconds_rust(model: Model, q: ArrayLike, zeta: ArrayLike, u: ArrayLike, repeats: int = 5) -> float: ...
