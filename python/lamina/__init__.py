"""lamina: Discrete Elastic Plates and Shells with IPC contact, from Python.

A scene (the same TOML keys as the ``lamina`` command line) is read with
:meth:`Scene.from_toml` or :meth:`Scene.from_dict`, built into a :class:`Sim`, and stepped
from Python: ``sim.step()``, ``sim.run(until=t, before_step=f)``. State arrays are numpy
float64 in SI units (m, m/s, N, J). Errors are exceptions: :class:`SceneError` for a scene
that cannot be read or built (with the command line's located message), :class:`SolveError`
for a failed step, ``ValueError`` for a bad array.
"""

from ._lamina import Scene, SceneError, Sim, SolveError, kinds, run_many, version

__all__ = ["Scene", "SceneError", "Sim", "SolveError", "kinds", "run_many", "version"]
__version__ = version()
