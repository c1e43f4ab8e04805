"""Type stubs for the compiled module `granrs._granrs` (kept by hand)."""

from typing import Any, Callable

import numpy as np
import numpy.typing as npt

__version__: str
SKIPS: list[str]
PACKING_LIMIT_FRACTION: float

class InstabilityError(Exception): ...

def validate_disks(
    width: float,
    x: npt.NDArray[np.float64],
    z: npt.NDArray[np.float64],
    radius: npt.NDArray[np.float64],
    mass: npt.NDArray[np.float64] | None,
    fixed: npt.NDArray[np.bool_],
    first_id: int = 0,
) -> None: ...
def candidate_pairs(
    width: float,
    positions: npt.NDArray[np.float64],
    radius: npt.NDArray[np.float64],
    skin: float,
    finder: str = "grid",
) -> npt.NDArray[np.int64]: ...
def scene_defaults() -> dict[str, Any]: ...
def disk_masses(density: float, radius: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
def contact_time(kn: float, m_a: float, m_b: float) -> float: ...

class Engine:
    def __init__(self, scene: Any, options: dict[str, Any] | None = None) -> None: ...
    def to_state(self) -> dict[str, Any]: ...
    @staticmethod
    def from_state(state: dict[str, Any]) -> Engine: ...
    def with_options(
        self,
        skin: float | None = None,
        finder: str | None = None,
        threads: int | None = None,
        max_overlap: float | None = None,
    ) -> Engine: ...
    @property
    def params(self) -> dict[str, Any]: ...
    @property
    def options(self) -> dict[str, Any]: ...
    @property
    def gravity(self) -> float: ...
    @property
    def density(self) -> float: ...
    @property
    def n_disks(self) -> int: ...
    def __len__(self) -> int: ...
    def run(self, steps: int, progress: Callable[[int, int], Any] | None = None) -> None: ...
    def relax(
        self,
        tol_force: float = 1e-4,
        tol_velocity: float = 1e-5,
        max_steps: int = 10_000_000,
        method: str = "fire",
        alpha: float = 0.3,
        check_every: int = 10,
        hold: int = 3,
        fire_dt_max: float = 2.0,
        fire: dict[str, float | int | bool] | None = None,
        trace: bool = False,
        sleep: dict[str, Any] | None = None,
        progress: Callable[[int, float, float], Any] | None = None,
    ) -> dict[str, Any]: ...
    @property
    def positions(self) -> npt.NDArray[np.float64]: ...
    @property
    def velocities(self) -> npt.NDArray[np.float64]: ...
    @property
    def omega(self) -> npt.NDArray[np.float64]: ...
    @property
    def radius(self) -> npt.NDArray[np.float64]: ...
    @property
    def mass(self) -> npt.NDArray[np.float64]: ...
    @property
    def fixed(self) -> npt.NDArray[np.bool_]: ...
    @property
    def time(self) -> float: ...
    @property
    def step_count(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @dt.setter
    def dt(self, value: float) -> None: ...
    def force_dt(self, dt: float) -> None: ...
    @property
    def dt_limit(self) -> float: ...
    @property
    def contact_time(self) -> float: ...
    @property
    def skin(self) -> float: ...
    @property
    def rebuilds(self) -> int: ...
    @property
    def pair_count(self) -> int: ...
    @property
    def memory_bytes(self) -> int: ...
    @property
    def sort_count(self) -> int: ...
    @property
    def threads(self) -> int: ...
    @property
    def width(self) -> float: ...
    @property
    def mean_diameter(self) -> float: ...
    @property
    def mean_free_mass(self) -> float: ...
    @property
    def frictional(self) -> bool: ...
    @property
    def sleep_counters(self) -> dict[str, int | float]: ...
    @property
    def asleep(self) -> npt.NDArray[np.bool_]: ...
    @property
    def sleep(self) -> dict[str, float | int] | None: ...
    def set_sleep(self, params: dict[str, float | int] | None) -> None: ...
    def set_velocities(self, v: npt.NDArray[np.float64]) -> None: ...
    def set_omega(self, w: npt.NDArray[np.float64]) -> None: ...
    def add_disks(
        self,
        x: npt.NDArray[np.float64],
        z: npt.NDArray[np.float64],
        radius: npt.NDArray[np.float64],
        mass: npt.NDArray[np.float64] | None,
        fixed: npt.NDArray[np.bool_],
    ) -> int: ...
    def apply_force(
        self,
        ids: npt.NDArray[np.int64],
        fx: npt.NDArray[np.float64],
        fz: npt.NDArray[np.float64],
        ramp_time: float,
    ) -> None: ...
    def external_forces(self) -> npt.NDArray[np.float64]: ...
    def net_forces(self) -> npt.NDArray[np.float64]: ...
    def net_torques(self) -> npt.NDArray[np.float64]: ...
    def contact_arrays(self) -> dict[str, np.ndarray]: ...
    def kinetic_energy(self) -> float: ...
    def elastic_energy(self) -> float: ...
    def potential_energy(self) -> float: ...
    def copy(self) -> Engine: ...
    def __copy__(self) -> Engine: ...
    def __deepcopy__(self, memo: Any) -> Engine: ...

# --- coarse graining (rust/python/cg.rs; wrapped by granrs.cg) --------------------------------
def cg_floor_stress(
    x_floor: npt.NDArray[np.float64],
    fz: npt.NDArray[np.float64],
    width: float,
    x: npt.NDArray[np.float64],
    w: npt.NDArray[np.float64],
    kernel: str = "gaussian",
    cutoff: float | None = None,
    derivative: int = 0,
    threads: int | None = None,
) -> npt.NDArray[np.float64]: ...
def cg_segments(
    width: float,
    positions: npt.NDArray[np.float64],
    radius: npt.NDArray[np.float64],
    fixed: npt.NDArray[np.bool_],
    i: npt.NDArray[np.int64],
    j: npt.NDArray[np.int64],
    force: npt.NDArray[np.float64],
    boundary: str = "contact",
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
def cg_stress(
    width: float,
    positions: npt.NDArray[np.float64],
    radius: npt.NDArray[np.float64],
    fixed: npt.NDArray[np.bool_],
    i: npt.NDArray[np.int64],
    j: npt.NDArray[np.int64],
    force: npt.NDArray[np.float64],
    points: npt.NDArray[np.float64],
    w: float,
    kernel: str = "gaussian",
    cutoff: float | None = None,
    boundary: str = "contact",
    threads: int | None = None,
    cull: bool = True,
) -> npt.NDArray[np.float64]: ...
def cg_density(
    width: float,
    positions: npt.NDArray[np.float64],
    values: npt.NDArray[np.float64],
    points: npt.NDArray[np.float64],
    w: float,
    kernel: str = "gaussian",
    cutoff: float | None = None,
    threads: int | None = None,
) -> npt.NDArray[np.float64]: ...
def cg_kinetic_stress(
    width: float,
    positions: npt.NDArray[np.float64],
    velocities: npt.NDArray[np.float64],
    mass: npt.NDArray[np.float64],
    points: npt.NDArray[np.float64],
    w: float,
    kernel: str = "gaussian",
    cutoff: float | None = None,
    threads: int | None = None,
) -> npt.NDArray[np.float64]: ...
def cg_line_integral(
    a: tuple[float, float],
    b: tuple[float, float],
    points: npt.NDArray[np.float64],
    w: float,
    kernel: str = "gaussian",
    cutoff: float | None = None,
) -> npt.NDArray[np.float64]: ...
def cg_kernel(
    points: npt.NDArray[np.float64],
    w: float,
    kernel: str = "gaussian",
    cutoff: float | None = None,
) -> npt.NDArray[np.float64]: ...

class StiffnessCore:
    """The stiffness of a static state (see `granrs.linear`)."""

    def __init__(self, engine: Engine) -> None: ...
    @staticmethod
    def at(
        engine: Engine,
        positions: npt.NDArray[np.float64],
        history_i: npt.NDArray[np.int64],
        history_j: npt.NDArray[np.int64],
        history_xi: npt.NDArray[np.float64],
        candidates_i: npt.NDArray[np.int64] | None = None,
        candidates_j: npt.NDArray[np.int64] | None = None,
    ) -> StiffnessCore: ...
    @property
    def frictional(self) -> bool: ...
    @property
    def n_disks(self) -> int: ...
    def contacts(self) -> dict[str, npt.NDArray[Any]]: ...
    def floppy(self, sliding: npt.NDArray[np.bool_]) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]: ...
    def assemble(
        self,
        sliding: npt.NDArray[np.bool_],
        rattlers: npt.NDArray[np.int64],
        free_rotations: npt.NDArray[np.int64],
    ) -> tuple[
        npt.NDArray[np.int64],
        npt.NDArray[np.int64],
        npt.NDArray[np.float64],
        npt.NDArray[np.int64],
        npt.NDArray[np.int64],
    ]: ...
    def increments(
        self, sliding: npt.NDArray[np.bool_], dq: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]: ...
    def slip_drive(self, dq: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...
    def contact_forces(self) -> npt.NDArray[np.float64]: ...
    def blocks(self, sliding: npt.NDArray[np.bool_], which: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]: ...
