"""Faults of the hardware path, and the fake cell's fault injector (issue 28).

A fault is something the cell does to an episode that a sweep planner cannot see coming:

* robot faults, mid-motion (:class:`~hardware.errors.RobotFault`): ``reflex`` (a collision or
  force reflex), ``connection`` (the control connection is lost), ``robot_error`` (libfranka's
  control exception);
* camera faults, per depth frame (:class:`SensorFault`): ``frame_dropped`` (the camera returns no
  frame), ``depth_nan`` (a frame of NaN depth), ``depth_empty`` (a frame without one return),
  ``frame_partial`` (a part of the image is missing).

What an episode does about one is ``backend.on_fault`` (:data:`POLICIES`): ``stop`` (the episode
stops, ``failed.json`` records the fault, the last sweep's checkpoint stays, so the same command
resumes it) or ``recover`` (the robot is recovered and the next sweep is planned from where it
stopped; a bad frame is re-taken, and what is valid is fused).

:class:`FaultSchedule` decides, for the fake robot and the fake camera, which sweeps meet which
fault (``backend.fake.faults``): chosen sweeps (``at_sweeps``, cycling through ``kinds``) and
random ones (each sweep with probability ``random_rate``, the kind drawn from ``kinds``). Every
draw depends only on ``seed`` and the sweep's number, so a resumed episode meets the same faults
at the same sweeps; a fault that was injected already (the run folder's ``faults.jsonl``) is not
injected again when its sweep is redone after a resume, as a real fault would not repeat.
"""

from __future__ import annotations

import numpy as np

from hardware.errors import HardwareError

__all__ = ["ROBOT_FAULTS", "CAMERA_FAULTS", "KINDS", "POLICIES", "SensorFault", "FaultSchedule", "Injection"]

ROBOT_FAULTS = ("reflex", "connection", "robot_error")
CAMERA_FAULTS = ("frame_dropped", "depth_nan", "depth_empty", "frame_partial")
KINDS = ROBOT_FAULTS + CAMERA_FAULTS
#: the values of ``backend.on_fault``
POLICIES = ("stop", "recover")

_KEY = "backend.fake.faults"
_SETTINGS = ("at_sweeps", "kinds", "random_rate", "seed", "at_fraction", "bad_frames")


class SensorFault(HardwareError):
    """A depth frame that cannot be used (``kind`` one of :data:`CAMERA_FAULTS`), or an observation
    left without one valid frame after its re-takes."""

    def __init__(self, kind: str, message: str):
        self.kind = kind
        super().__init__(message)


class Injection:
    """One fault to inject: ``kind``, and for a robot fault how far into the motion it strikes
    (``at_fraction`` of its duration), for a camera fault how many frames in a row are bad and,
    for ``frame_partial``, which half of the image is missing (``part``: top, bottom, left, right)."""

    def __init__(self, sweep: int, kind: str, at_fraction: float, bad_frames: int, part: str):
        self.sweep, self.kind, self.at_fraction, self.bad_frames, self.part = sweep, kind, at_fraction, bad_frames, part

    @property
    def source(self) -> str:
        return "robot" if self.kind in ROBOT_FAULTS else "camera"

    def to_dict(self) -> dict:
        d = {"sweep": self.sweep, "kind": self.kind, "source": self.source, "injected": True}
        if self.source == "robot":
            d["at_fraction"] = self.at_fraction
        else:
            d["bad_frames"] = self.bad_frames
            if self.kind == "frame_partial":
                d["part"] = self.part
        return d


class FaultSchedule:
    """``backend.fake.faults``: which sweeps the fake robot and camera fault at (module docstring).

    Args:
        at_sweeps: sweep numbers (1 = the first sweep) that meet a fault, the kinds taken from
            ``kinds`` in turn.
        kinds: the kinds injected (:data:`KINDS`).
        random_rate: the probability that any other sweep meets a fault (0 to 1).
        seed: the injector's seed (its draws never touch the episode's or the camera's generators).
        at_fraction: a robot fault strikes this fraction of the way through the motion (0 to 1,
            exclusive); ``null``: drawn per fault between 0.1 and 0.9.
        bad_frames: a camera fault spoils this many frames in a row.
    """

    def __init__(self, at_sweeps=(), kinds=KINDS, random_rate: float = 0.0, seed: int = 0,
                 at_fraction: float | None = 0.5, bad_frames: int = 1):
        at = list(at_sweeps or [])
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in at):
            raise ValueError(f"{_KEY}.at_sweeps={at!r} must be a list of sweep numbers (integers from 1)")
        kinds = [kinds] if isinstance(kinds, str) else list(kinds or [])
        bad = [k for k in kinds if k not in KINDS]
        if bad or not kinds:
            raise ValueError(f"{_KEY}.kinds={kinds!r}: {'no kind given' if not kinds else f'{bad[0]!r} is not a fault'}; "
                             f"allowed: {', '.join(KINDS)}")
        if isinstance(random_rate, bool) or not isinstance(random_rate, (int, float)) or not 0 <= random_rate <= 1:
            raise ValueError(f"{_KEY}.random_rate={random_rate!r} must be a probability in [0, 1]")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"{_KEY}.seed={seed!r} must be a non-negative integer")
        if at_fraction is not None and (isinstance(at_fraction, bool) or not isinstance(at_fraction, (int, float))
                                        or not 0 < at_fraction < 1):
            raise ValueError(f"{_KEY}.at_fraction={at_fraction!r} must be in (0, 1), or null (drawn per fault)")
        if isinstance(bad_frames, bool) or not isinstance(bad_frames, int) or bad_frames < 1:
            raise ValueError(f"{_KEY}.bad_frames={bad_frames!r} must be a positive number of frames")
        self.at_sweeps, self.kinds = at, kinds
        self.random_rate, self.seed = float(random_rate), int(seed)
        self.at_fraction, self.bad_frames = at_fraction, int(bad_frames)
        #: sweeps whose fault was injected already (not injected again when the sweep is redone)
        self.fired: set[int] = set()

    @classmethod
    def from_config(cls, node) -> "FaultSchedule | None":
        """The schedule of a ``backend.fake.faults`` mapping (``None`` when it injects nothing)."""
        if node is None:
            return None
        if not isinstance(node, dict):
            raise ValueError(f"{_KEY}={node!r} must be a group of settings ({', '.join(_SETTINGS)})")
        unknown = sorted(set(node) - set(_SETTINGS))
        if unknown:
            raise ValueError(f"{_KEY}.{unknown[0]} is not a setting; valid settings: {', '.join(_SETTINGS)}")
        schedule = cls(**node)
        return schedule if schedule.active else None

    @property
    def active(self) -> bool:
        return bool(self.at_sweeps) or self.random_rate > 0

    def sources(self) -> set[str]:
        """Which fakes this schedule needs: ``robot``, ``camera``."""
        return {"robot" if k in ROBOT_FAULTS else "camera" for k in self.kinds}

    def draw(self, sweep: int) -> Injection | None:
        """The fault sweep ``sweep`` meets, or ``None`` (and ``None`` once it was injected)."""
        if sweep in self.fired:
            return None
        rng = np.random.default_rng([self.seed, sweep])
        u, pick, frac, part = rng.random(), rng.integers(len(self.kinds)), rng.uniform(0.1, 0.9), rng.integers(4)
        if sweep in self.at_sweeps:
            kind = self.kinds[self.at_sweeps.index(sweep) % len(self.kinds)]
        elif u < self.random_rate:
            kind = self.kinds[int(pick)]
        else:
            return None
        self.fired.add(sweep)
        at = float(frac) if self.at_fraction is None else float(self.at_fraction)
        return Injection(sweep, kind, at, self.bad_frames, ("top", "bottom", "left", "right")[int(part)])
