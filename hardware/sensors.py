"""Height-map sources for the hardware backend: a depth camera (Intel RealSense, or a fake one that
renders a world) fused through :class:`tabletop.sensing.HeightMapFuser` — the same code path as the
simulator's virtual camera — and a replay source for recorded files.

Camera conventions: depth images in metres along the optical axis (OpenCV camera frame: z forward,
x right, y down), intrinsics ``K`` (3 x 3), extrinsics ``T_table_cam`` (4 x 4) from configuration.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from hardware.robots import HardwareUnavailable
from tabletop.heightmap import Grid, HeightMap
from tabletop.sensing import HeightMapFuser, depth_to_points, transform_points

__all__ = ["DepthHeightMapSource", "FakeDepthCamera", "RealSenseCamera", "ReplaySource", "render_depth"]

log = logging.getLogger("sandsim.hardware")


def render_depth(heightmap: HeightMap, K: np.ndarray, T_table_cam: np.ndarray, shape_px: tuple[int, int],
                 samples_per_cell: int = 8) -> np.ndarray:
    """Depth image ``(H, W)`` (metres; 0 = no return) of a height map's surface seen by a pinhole
    camera, by z-buffering a dense sampling of each cell's top face (the table top outside the
    material is the face at height 0)."""
    g = heightmap.grid
    n = int(samples_per_cell)
    off = (np.arange(n) + 0.5) / n
    x0, _, y0, _ = g.extent_m
    xs = x0 + (np.arange(g.shape[0])[:, None] + off[None, :]).ravel() * g.resolution_m
    ys = y0 + (np.arange(g.shape[1])[:, None] + off[None, :]).ravel() * g.resolution_m
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    Z = np.repeat(np.repeat(heightmap.heights_m, n, axis=0), n, axis=1)
    pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
    cam = transform_points(pts, np.linalg.inv(T_table_cam))
    front = cam[:, 2] > 1e-6
    cam = cam[front]
    u = np.floor(K[0, 0] * cam[:, 0] / cam[:, 2] + K[0, 2]).astype(int)
    v = np.floor(K[1, 1] * cam[:, 1] / cam[:, 2] + K[1, 2]).astype(int)
    H, W = shape_px
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    depth = np.full(H * W, np.inf)
    np.minimum.at(depth, v[ok] * W + u[ok], cam[ok, 2])
    depth[~np.isfinite(depth)] = 0.0
    return depth.reshape(H, W)


class FakeDepthCamera:
    """A depth camera that renders the current height map of a world (``observe_world()``), with
    Gaussian depth noise of ``noise_m``. :meth:`inject` spoils its next frames (a camera fault of
    :data:`hardware.faults.CAMERA_FAULTS`: no frame, NaN depth, no returns, half the image missing)."""

    def __init__(self, observe_world, K: np.ndarray, T_table_cam: np.ndarray, shape_px: tuple[int, int],
                 noise_m: float = 0.001, seed: int = 0):
        self.observe_world = observe_world
        self.K, self.T_table_cam, self.shape_px = K, T_table_cam, tuple(shape_px)
        self.noise_m = float(noise_m)
        self.rng = np.random.default_rng(seed)
        self._bad: list[tuple[str, str]] = []  # (kind, part) of the next frames to spoil

    def inject(self, kind: str, frames: int = 1, part: str = "left") -> None:
        """Spoil the next ``frames`` frames with ``kind``; ``part`` (top, bottom, left, right) is
        the half of the image a ``frame_partial`` misses."""
        from hardware.faults import CAMERA_FAULTS

        if kind not in CAMERA_FAULTS:
            raise ValueError(f"camera fault {kind!r}; choose one of {CAMERA_FAULTS}")
        self._bad = [(kind, part)] * int(frames)

    def depth_frame(self) -> tuple[np.ndarray | None, np.ndarray]:
        """``(depth (H, W) in metres, K)``; ``(None, K)`` when the frame was dropped."""
        kind, part = self._bad.pop(0) if self._bad else (None, None)
        if kind == "frame_dropped":
            return None, self.K
        depth = render_depth(self.observe_world(), self.K, self.T_table_cam, self.shape_px)
        if self.noise_m > 0:
            valid = depth > 0
            depth[valid] += self.rng.normal(0.0, self.noise_m, int(valid.sum()))
        if kind == "depth_nan":
            depth[:] = np.nan
        elif kind == "depth_empty":
            depth[:] = 0.0
        elif kind == "frame_partial":
            H, W = depth.shape
            half = {"top": (slice(0, H // 2), slice(None)), "bottom": (slice(H // 2, H), slice(None)),
                    "left": (slice(None), slice(0, W // 2)), "right": (slice(None), slice(W // 2, W))}[part]
            depth[half] = 0.0
        return depth, self.K

    def close(self) -> None:
        pass


class RealSenseCamera:
    """Intel RealSense depth stream through pyrealsense2 (imported here, never at module import).

    Raises :class:`~hardware.robots.HardwareUnavailable` when the SDK or a device is missing.
    """

    def __init__(self, width_px: int = 640, height_px: int = 480, fps: int = 30, serial: str | None = None):
        try:
            import pyrealsense2 as rs
        except (ImportError, OSError) as exc:
            raise HardwareUnavailable(
                "backend.sensor=realsense needs pyrealsense2 (pip install 'sandsim[realsense]'; on Linux it also "
                f"needs the system library libusb-1.0): {exc}") from None
        self._rs = rs
        ctx = rs.context()
        serials = [d.get_info(rs.camera_info.serial_number) for d in ctx.query_devices()]
        if not serials:
            raise HardwareUnavailable("backend.sensor=realsense: no RealSense camera is connected")
        if serial is not None and str(serial) not in serials:
            raise HardwareUnavailable(f"backend.camera.serial={serial!r} is not connected; found {serials}")
        self._pipe = rs.pipeline()
        cfg = rs.config()
        if serial is not None:
            cfg.enable_device(str(serial))
        cfg.enable_stream(rs.stream.depth, int(width_px), int(height_px), rs.format.z16, int(fps))
        profile = self._pipe.start(cfg)
        self._scale = profile.get_device().first_depth_sensor().get_depth_scale()
        intr = profile.get_stream(rs.stream.depth).as_video_stream_profile().get_intrinsics()
        # librealsense's principal point is in pixel-index coordinates; sandsim's K uses pixel-edge
        # coordinates (pixel u's centre at u + 1/2), hence the half-pixel shift
        self.K = np.array([[intr.fx, 0, intr.ppx + 0.5], [0, intr.fy, intr.ppy + 0.5], [0, 0, 1.0]])

    def depth_frame(self) -> tuple[np.ndarray | None, np.ndarray]:
        """``(depth (H, W) in metres, K)``; ``(None, K)`` when no frame arrived in time."""
        try:
            frames = self._pipe.wait_for_frames()
        except RuntimeError as exc:  # librealsense: "Frame didn't arrive within 5000"
            log.warning("realsense: no depth frame (%s)", exc)
            return None, self.K
        depth = np.asanyarray(frames.get_depth_frame().get_data()).astype(float) * self._scale
        return depth, self.K

    def close(self) -> None:
        self._pipe.stop()


class DepthHeightMapSource:
    """``observe()`` grabs ``frames`` depth images, back-projects each (:func:`depth_to_points`), moves
    the points into the table frame (:func:`transform_points` with ``T_table_cam``) and fuses them
    (:class:`HeightMapFuser`: crop, per-cell binning, outlier rejection, per-cell Kalman fusion).

    Every frame is checked first (:meth:`check_frame`): none at all (``frame_dropped``), no valid
    depth (``depth_nan`` where it is NaN, else ``depth_empty``), or fewer valid pixels than
    ``min_valid_fraction`` of the fullest frame seen since :meth:`reset` (``frame_partial``). With
    ``recover=False`` a bad frame raises :class:`~hardware.faults.SensorFault`; with ``recover=True``
    it is re-taken, up to ``retakes`` extra frames per observation, and if ``frames`` good frames
    are still missing the valid pixels of the partial frames are fused too (a :class:`SensorFault`
    only when not one frame had any). :attr:`last_faults` lists what the last observation met.
    Good frames are fused exactly as without the check."""

    def __init__(self, camera, grid: Grid, T_table_cam: np.ndarray, frames: int = 3, recover: bool = False,
                 retakes: int = 3, min_valid_fraction: float = 0.8, **fuser_kwargs):
        if frames < 1:
            raise ValueError(f"backend.camera.frames={frames} must be at least 1")
        if isinstance(retakes, bool) or not isinstance(retakes, int) or retakes < 0:
            raise ValueError(f"backend.camera.retakes={retakes!r} must be a non-negative number of frames")
        if not 0 < min_valid_fraction <= 1:
            raise ValueError(f"backend.camera.min_valid_fraction={min_valid_fraction!r} must be in (0, 1]")
        self.camera = camera
        self.T_table_cam = np.asarray(T_table_cam, dtype=float)
        self.frames = int(frames)
        self.recover, self.retakes, self.min_valid_fraction = bool(recover), retakes, float(min_valid_fraction)
        self.fuser = HeightMapFuser(grid, **fuser_kwargs)
        self._fullest = 0  # valid pixels of the fullest frame since reset
        self.last_faults: list[dict] = []
        self.last_recovery: dict = {}

    def reset(self) -> None:
        self.fuser.reset()
        self._fullest = 0

    def check_frame(self, depth) -> str | None:
        """The fault of one frame (see the class docstring), or ``None`` for a good frame."""
        if depth is None:
            return "frame_dropped"
        valid = int(np.count_nonzero(np.isfinite(depth) & (depth > 0)))
        if valid == 0:
            return "depth_nan" if np.isnan(depth).any() else "depth_empty"
        if valid < self.min_valid_fraction * self._fullest:
            return "frame_partial"
        self._fullest = max(self._fullest, valid)
        return None

    def observe(self) -> HeightMap:
        from hardware.faults import SensorFault

        self.last_faults, self.last_recovery = [], {}
        good, partial, taken = 0, [], 0
        while good < self.frames and taken < self.frames + (self.retakes if self.recover else 0):
            depth, K = self.camera.depth_frame()
            taken += 1
            kind = self.check_frame(depth)
            if kind is None:
                self.fuser.update(transform_points(depth_to_points(depth, K), self.T_table_cam))
                good += 1
                continue
            self.last_faults.append({"kind": kind, "frame": taken})
            log.warning("depth camera: frame %d of this observation is bad (%s)", taken, kind)
            if not self.recover:
                raise SensorFault(kind, f"depth camera fault: {kind} (frame {taken} of this observation); "
                                        f"backend.on_fault=recover re-takes bad frames")
            if kind == "frame_partial":
                partial.append((depth, K))
        if good < self.frames:
            if good == 0 and not partial:
                raise SensorFault(self.last_faults[-1]["kind"], f"depth camera fault: no valid frame in {taken} "
                                  f"(backend.camera.retakes={self.retakes}): {[f['kind'] for f in self.last_faults]}")
            for depth, K in partial[:self.frames - good]:  # what is valid of them
                self.fuser.update(transform_points(depth_to_points(depth, K), self.T_table_cam))
        if self.last_faults:
            self.last_recovery = {"frames_taken": taken, "good_frames": good,
                                  "partial_frames_fused": min(len(partial), self.frames - good)}
        return self.fuser.heightmap()

    def close(self) -> None:
        self.camera.close()


class ReplaySource:
    """Replays recorded observations, one file per ``observe()`` in name order.

    ``path`` is a file or a folder of ``.npy`` / ``.npz`` files. An ``.npz`` holds either
    ``heights_m`` (a height map on the episode's grid, used as is), or ``points_m`` (N, 3) with an
    optional ``frame`` (``"table"`` or ``"camera"``), or ``depth_m`` (H, W) with ``K``; an ``.npy`` is a
    point cloud in ``frame``. Clouds and depth go through the same fuser as a live camera. After the
    last file the last observation is repeated.
    """

    def __init__(self, path, grid: Grid, T_table_cam: np.ndarray, frame: str = "table", **fuser_kwargs):
        if path is None:
            raise ValueError("backend.sensor=replay needs backend.replay_path (a .npy/.npz file or a folder)")
        p = Path(path)
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.suffix in (".npy", ".npz"))
        elif p.is_file():
            files = [p]
        else:
            raise FileNotFoundError(f"backend.replay_path={str(path)!r} does not exist")
        if not files:
            raise ValueError(f"backend.replay_path={str(path)!r} holds no .npy or .npz files")
        if frame not in ("table", "camera"):
            raise ValueError(f"backend.replay_frame={frame!r}; choose 'table' or 'camera'")
        self.files, self.grid, self.frame = files, grid, frame
        self.T_table_cam = np.asarray(T_table_cam, dtype=float)
        self.fuser = HeightMapFuser(grid, **fuser_kwargs)
        self._next = 0
        self._last: HeightMap | None = None

    def reset(self) -> None:
        self.fuser.reset()
        self._next = 0

    def _points(self, arr: np.ndarray, frame: str) -> np.ndarray:
        return arr if frame == "table" else transform_points(arr, self.T_table_cam)

    def observe(self) -> HeightMap:
        if self._next >= len(self.files):
            log.warning("replay: %d files used up; repeating the last observation", len(self.files))
            return self._last
        f = self.files[self._next]
        self._next += 1
        if f.suffix == ".npy":
            self._last = self.fuser.update(self._points(np.load(f), self.frame))
            return self._last
        with np.load(f, allow_pickle=False) as z:
            if "heights_m" in z:
                h = z["heights_m"]
                if h.shape != self.grid.shape:
                    raise ValueError(f"replay file {f}: heights_m is {h.shape}, the grid is {self.grid.shape}")
                self._last = HeightMap(h, self.grid)
            elif "points_m" in z:
                frame = str(z["frame"]) if "frame" in z else self.frame
                self._last = self.fuser.update(self._points(z["points_m"], frame))
            elif "depth_m" in z and "K" in z:
                pts = transform_points(depth_to_points(z["depth_m"], z["K"]), self.T_table_cam)
                self._last = self.fuser.update(pts)
            else:
                raise ValueError(f"replay file {f} has none of heights_m, points_m, depth_m+K (keys {list(z)})")
        return self._last

    def close(self) -> None:
        pass

