"""sandsim: shaping granular material by sweeping, planned with optimal transport.

The package stands in layers, each importing only those below it (tests/test_layers.py):

* :mod:`sandsim.tasks`: the shaping tasks' targets and the initial distributions of material.
* :mod:`sandsim.world`: the world interface and its backends (:mod:`sandsim.world.backends`: the push
  model, the simulator, the hardware); the Taichi PBD simulator itself is :mod:`sandsim.world.sim`.
* :mod:`sandsim.experiment`: one episode, multiruns, checkpoints, config comparison, Rerun logging.
* At the top, what a user runs or imports: ``python -m sandsim`` (an episode or a multirun),
  :mod:`sandsim.validate` (physical validation), :mod:`sandsim.report` (a multirun's tables),
  :mod:`sandsim.dataset` (transitions for learning) and :mod:`sandsim.envs` (the Gymnasium environment).

Importing ``sandsim`` never imports Taichi or initialises it; the simulator initialises Taichi when a
scene is built.
"""

__version__ = "0.1.0"
