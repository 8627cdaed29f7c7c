"""sandsim: shaping granular material by sweeping, planned with optimal transport.

Importing ``sandsim`` never imports Taichi or initialises it; the simulator lives in
``sandsim.sim`` and initialises Taichi when a scene is built.
"""

__version__ = "0.1.0"
