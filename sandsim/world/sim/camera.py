"""A virtual top-down depth camera over the workspace.

It ray-casts the particles (spheres) and the table through an ideal pinhole camera (OpenCV
convention: z forward, x right, y down), adds optional Gaussian depth noise, and hands the image
to the same sensing path real depth images take (:mod:`tabletop.sensing`: back-projection,
transform to the table frame, fusion into the 2 cm height map).
"""



import numpy as np
import taichi as ti

from sandsim.world.sim.kernels import FA2, V3A

__all__ = ["DepthCamera", "render_depth"]


@ti.kernel
def render_depth(x: V3A, n: ti.i32, r: ti.f32, depth: FA2, fx: ti.f32, fy: ti.f32, cx: ti.f32, cy: ti.f32,
                 tx: ti.f32, ty: ti.f32, tz: ti.f32):
    """Depth (m along the optical axis) of the first hit per pixel centre, for a camera at
    ``(tx, ty, tz)`` looking straight down; the table (z = 0) is at depth ``tz`` everywhere.

    A pixel ray ``t * (u', v', 1)`` hits a sphere of centre ``q`` (camera frame) at the smaller
    root of ``|t d - q|^2 = r^2``; each particle splats into the pixels its disc covers and keeps
    the nearest hit with an atomic minimum.
    """
    H, W = depth.shape[0], depth.shape[1]
    for a, b in depth:
        depth[a, b] = tz
    for i in range(n):
        q = ti.math.vec3(x[i].x - tx, -(x[i].y - ty), tz - x[i].z)
        if q.z > r:
            uc = fx * q.x / q.z + cx
            vc = fy * q.y / q.z + cy
            rad = fx * r / (q.z - r) + 1.0
            u0 = ti.max(ti.cast(ti.floor(uc - rad), ti.i32), 0)
            u1 = ti.min(ti.cast(ti.ceil(uc + rad), ti.i32), W - 1)
            v0 = ti.max(ti.cast(ti.floor(vc - rad), ti.i32), 0)
            v1 = ti.min(ti.cast(ti.ceil(vc + rad), ti.i32), H - 1)
            for v in range(v0, v1 + 1):
                for u in range(u0, u1 + 1):
                    d = ti.math.vec3((u + 0.5 - cx) / fx, (v + 0.5 - cy) / fy, 1.0)
                    A = d.dot(d)
                    B = -2.0 * d.dot(q)
                    C = q.dot(q) - r * r
                    disc = B * B - 4.0 * A * C
                    if disc >= 0.0:
                        t = (-B - ti.sqrt(disc)) / (2.0 * A)
                        if t > 0.0:
                            ti.atomic_min(depth[v, u], t)


class DepthCamera:
    """A pinhole depth camera ``height_m`` above the table centre ``centre_m``, looking down.

    Args:
        centre_m: (x, y) below the camera, table frame (m).
        height_m: camera height above the table top (m).
        width_px, height_px: image size; the field of view is chosen so the image covers
            ``view_m`` metres across at the table.
        view_m: the table width the image spans (m).
        noise_m: standard deviation of additive Gaussian depth noise (m); 0 for none.
        seed: noise seed.
    """

    def __init__(self, centre_m=(0.25, 0.25), height_m: float = 0.8, width_px: int = 320, height_px: int = 320,
                 view_m: float = 0.6, noise_m: float = 0.0, seed: int = 0):
        if not height_m > 0 or width_px < 8 or height_px < 8 or not view_m > 0 or noise_m < 0:
            raise ValueError("camera: need height_m > 0, images of at least 8 px, view_m > 0, noise_m >= 0")
        self.centre_m = (float(centre_m[0]), float(centre_m[1]))
        self.height_m = float(height_m)
        self.shape = (int(height_px), int(width_px))
        self.view_m = float(view_m)
        self.noise_m = float(noise_m)
        self.rng = np.random.default_rng([int(seed), 4242])
        f = width_px * height_m / view_m
        self.K = np.array([[f, 0.0, width_px / 2], [0.0, f, height_px / 2], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        T[:3, :3] = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # camera axes in the table frame
        T[:3, 3] = (self.centre_m[0], self.centre_m[1], self.height_m)
        self.T_table_cam = T
        self._depth = None

    @property
    def pixel_m(self) -> float:
        """Pixel footprint on the table (m)."""
        return self.view_m / self.shape[1]

    def render(self, positions_field, n: int, radius_m: float) -> np.ndarray:
        """Depth image ``(H, W)`` (m) of ``n`` particles of ``radius_m`` held in a Taichi vec3 array."""
        if self._depth is None:
            self._depth = ti.ndarray(ti.f32, self.shape)
        K = self.K
        render_depth(positions_field, n, radius_m, self._depth, K[0, 0], K[1, 1], K[0, 2], K[1, 2],
                     self.centre_m[0], self.centre_m[1], self.height_m)
        depth = self._depth.to_numpy().astype(float)
        if self.noise_m > 0:
            depth = depth + self.rng.normal(0.0, self.noise_m, depth.shape)
        return depth

    def points_table(self, depth_m: np.ndarray) -> np.ndarray:
        """The depth image as a table-frame point cloud ``(N, 3)`` via :mod:`tabletop.sensing`."""
        from tabletop.sensing import depth_to_points, transform_points

        return transform_points(depth_to_points(depth_m, self.K), self.T_table_cam)
