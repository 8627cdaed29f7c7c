"""Hardware backend: Franka robots, trajectories and real depth sensors (vendor SDKs imported lazily)."""
