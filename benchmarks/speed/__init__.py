"""Speed benchmarks: the simulator, the Gymnasium environment, the W1 solvers and planners, the hardware path."""
