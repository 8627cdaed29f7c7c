"""The Taichi PBD granular simulator (``backend=sim``).

Importing this package does not start Taichi; :func:`ensure_taichi` (called when a solver is
built) does. Public API: :class:`Scene` (build a scene for a material, place or spawn particles,
step, read positions and height maps, execute sweeps or arbitrary spatula paths),
:class:`GranularSolver` and :class:`SolverParams` (the PBD solver), :class:`Material` and
:func:`load_material`, :class:`DepthCamera`.
"""

from sandsim.world.sim.materials import Material, load_material, material_names
from sandsim.world.sim.runtime import ARCHS, ensure_taichi

__all__ = ["Scene", "SpatulaParams", "GranularSolver", "SolverParams", "SimulationError", "Material",
           "load_material", "material_names", "DepthCamera", "ensure_taichi", "ARCHS", "sweep_tool_path"]


def __getattr__(name):  # the Taichi-importing modules load lazily
    if name in ("Scene", "SpatulaParams", "sweep_tool_path"):
        from sandsim.world.sim import scene

        return getattr(scene, name)
    if name in ("GranularSolver", "SolverParams", "SimulationError"):
        from sandsim.world.sim import solver

        return getattr(solver, name)
    if name == "DepthCamera":
        from sandsim.world.sim.camera import DepthCamera

        return DepthCamera
    raise AttributeError(name)
