"""Types of the native module (units SI: m, s, m/s, N, J)."""

from os import PathLike
from typing import Any, Callable, Optional, Sequence

import numpy as np
import numpy.typing as npt

class SceneError(Exception):
    """A scene that cannot be read or built; the message says where (file:line:column, key)."""

class SolveError(Exception):
    """A step or static solve that failed; the message says what to try."""

class Scene:
    @staticmethod
    def from_toml(path: str | PathLike[str], set: Optional[dict[str, Any]] = None) -> Scene:
        """The scene in a TOML file, with `set` overrides (the CLI's ``--set key=value``)."""
    @staticmethod
    def from_dict(
        d: dict[str, Any], set: Optional[dict[str, Any]] = None, dir: Optional[str | PathLike[str]] = None
    ) -> Scene:
        """The scene given as a dict of the scene file's keys; relative files are found in `dir`."""
    @staticmethod
    def from_state(
        path: str | PathLike[str], state: str | PathLike[str], set: Optional[dict[str, Any]] = None
    ) -> Scene:
        """The scene in `path` continuing from a state file (``initial.state``)."""
    @property
    def toml(self) -> str:
        """The scene as TOML text."""
    def build(self) -> Sim:
        """A new simulation at the scene's start state."""
    def run_to_folder(self, out: Optional[str | PathLike[str]] = None) -> str:
        """Run to the end as ``lamina run`` does, writing the output folder; returns summary.json's text."""

class Sim:
    @property
    def t(self) -> float:
        """Time (s); for a static scene the load factor (0 or 1)."""
    @property
    def step_index(self) -> int:
        """Steps completed."""
    @property
    def end(self) -> tuple[int, float]:
        """The scene's number of steps and end time (s)."""
    @property
    def n_nodes(self) -> int: ...
    @property
    def q(self) -> npt.NDArray[np.float64]:
        """Node positions (m), a new (n_nodes, 3) array."""
    @property
    def v(self) -> npt.NDArray[np.float64]:
        """Node velocities (m/s), a new (n_nodes, 3) array."""
    @property
    def dofs(self) -> dict[str, npt.NDArray[np.float64]]:
        """DOF groups beyond node positions (e.g. ``edge_rotation``, rad), by name."""
    def set_q(self, q: npt.ArrayLike) -> None:
        """Set node positions (m): (n_nodes, 3), finite, admitted by every contact term (else ValueError)."""
    def set_v(self, v: npt.ArrayLike) -> None:
        """Set node velocities (m/s): (n_nodes, 3), finite."""
    def set(self, key: str, value: Any) -> None:
        """Change a scene key between steps (the model rebuilt, the state and histories kept)."""
    def set_param(self, term: str, key: str, value: Any) -> None:
        """Change parameter `key` of the term named (or of kind) `term`."""
    def step(self) -> dict[str, Any]:
        """One step; its report: step, time (s), dt (s), substeps, dt_halvings, newton_iterations, residual (N)."""
    def run(
        self, until: Optional[float] = None, before_step: Optional[Callable[[Sim], None]] = None
    ) -> Optional[dict[str, Any]]:
        """Step until `until` (s; default the scene's end), calling `before_step(sim)` before each step."""
    def energy(self) -> float:
        """Stored elastic energy (J)."""
    def term_energies(self) -> dict[str, float]:
        """Stored energy (J) per term name."""
    def gradient(self) -> npt.NDArray[np.float64]:
        """Gradient of the elastic energy over every DOF (N; node coordinates first)."""
    def hessian(self) -> tuple[Any, npt.NDArray[np.uintp]]:
        """Hessian (N/m) of the elastic energy on the free DOFs (scipy.sparse CSR) and the DOF map."""
    def reactions(self) -> npt.NDArray[np.float64]:
        """Reaction forces (N) on the fixed DOFs, (n_nodes, 3)."""
    def write_vtu(self, path: str | PathLike[str]) -> None:
        """Write the current state as the VTU frame ``lamina run`` writes, atomically."""
    def write_state(self, path: str | PathLike[str]) -> None:
        """Write the state as a lamina state file (JSON), atomically."""

def kinds() -> list[tuple[str, str]]:
    """The registered term kinds and their summaries."""

def run_many(scenes: Sequence[Scene], threads: int = 2) -> list[npt.NDArray[np.float64]]:
    """Run each scene to its end in `threads` threads; their final node positions (m)."""

def version() -> str: ...
