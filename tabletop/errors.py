"""The error a world raises when it cannot go on, shared by the backends that raise it (the simulator,
the hardware) and the episode loop that catches it."""

from __future__ import annotations

__all__ = ["WorldError"]


class WorldError(RuntimeError):
    """The world cannot go on (a simulation blew up, a robot faulted); the episode stops, keeping
    the metrics it has written so far."""
