"""Rerun recording of an episode: ``run.rrd`` in the run folder (open it with ``rerun run.rrd``).

:class:`RerunLogger` is an :class:`~sandsim.experiment.episode.EpisodeCallback`. It observes the episode and logs,
on a ``sweep`` timeline (sequence: 0 is the initial state, ``k`` the state after sweep ``k``):

==============================  ==============================================================
entity                          content
==============================  ==============================================================
``world/table``                 the workspace outline (static), table frame, metres, z up
``world/heightmap/current``     the current height map as 3-D bars (one box per occupied cell)
``world/heightmap/target``      the target height map as wireframe bars (logged at sweep 0)
``world/particles``             particle positions, only for worlds that have them
                                (:meth:`~sandsim.world.World.particles_m` is not ``None``)
``world/sweep/chosen``          the executed sweep, an arrow from ``X_start`` to ``X_end``
``world/sweep/patch``           its swept rectangle ``P`` (``width_m`` wide)
``world/sweep/candidates``      the planner's candidate sweeps (``planner.last_info``), coloured
                                by proxy score ``g(T, a)`` (OURS only)
``world/spatula``               the blade (a box ``width_m`` x 1 cm x 5 cm) along the sweep; its
                                poses are also on a finer ``motion`` timeline
``world/transport/edges``       the ``top_edges`` heaviest edges ``(X_S,i -> X_T,j)`` of the
                                planner's transport plan ``T*`` (planners that solve OT)
``maps/current``, ``maps/target``  the height maps as depth images (x right, y up), metres
``maps/current/sweep``          the executed sweep drawn on the current map, pixels
``metrics/emd_mm``, ``metrics/iou``, ``metrics/plan_ms``  time series
==============================  ==============================================================

Output is crash-safe: the stream goes to ``.run.rrd.partial`` and is renamed to ``run.rrd`` only
when the episode ends (also when it ends with a world failure), so a ``run.rrd`` is always whole.
"""

from __future__ import annotations

import inspect
import os
from pathlib import Path

import numpy as np

from sandsim.experiment.episode import EpisodeCallback

__all__ = ["RerunLogger", "blueprint", "ENTITIES"]

ENTITIES = (
    "world/table", "world/heightmap/current", "world/heightmap/target", "world/sweep/chosen",
    "world/sweep/patch", "world/sweep/candidates", "world/spatula", "world/transport/edges",
    "world/particles", "maps/current", "maps/target", "maps/current/sweep",
    "metrics/emd_mm", "metrics/iou", "metrics/plan_ms",
)

_BLADE_THICKNESS_M = 0.01
_BLADE_HEIGHT_M = 0.05
_GREEN, _RED, _GREY = (40, 180, 60), (220, 50, 40), (150, 150, 150)


def blueprint():
    """The default layout: the 3-D scene, the two height maps, EMD and IoU over sweeps."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="scene"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/maps/current", name="current height map"),
                rrb.Spatial2DView(origin="/maps/target", name="target height map"),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/metrics/emd_mm", name="EMD (mm)"),
                rrb.TimeSeriesView(origin="/metrics/iou", name="IoU"),
            ),
            column_shares=[2, 1, 1],
        ),
        rrb.TimePanel(timeline="sweep"),
        collapse_panels=False,
    )


class RerunLogger(EpisodeCallback):
    """Write the episode to a Rerun recording at ``path``.

    Args:
        path: the ``.rrd`` file to write (its folder is created).
        top_edges: how many of the heaviest transport edges to draw per sweep.
        max_particles: draw at most this many particles (a fixed, evenly strided subset), so a
            50-sweep recording of a 100k-particle simulation stays small.
        motion_poses: spatula poses logged along each straight sweep on the ``motion`` timeline.
        application_id: the Rerun application id (the viewer groups recordings by it).
    """

    def __init__(self, path, top_edges: int = 30, max_particles: int = 20000, motion_poses: int = 8,
                 application_id: str = "sandsim"):
        if path is None or str(path) == "":
            raise ValueError("rerun logger: path must name the .rrd file to write")
        if int(top_edges) < 0 or int(max_particles) < 0 or int(motion_poses) < 1:
            raise ValueError("rerun logger: top_edges and max_particles must be >= 0 and motion_poses >= 1")
        self.path = Path(path)
        self.top_edges = int(top_edges)
        self.max_particles = int(max_particles)
        self._subset = False  # a strided subset is drawn: read the particles in spawn order
        self.motion_poses = int(motion_poses)
        self.application_id = application_id
        self._rec = None
        self._partial: Path | None = None

    # -- episode hooks ---------------------------------------------------------------------------

    def on_start(self, episode, initial, target) -> None:
        import rerun as rr

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._partial = self.path.with_name(f".{self.path.name}.partial")
        rec_id = f"{episode.meta.get('task')}_{episode.meta.get('planner')}_{episode.meta.get('init')}_s{episode.seed}"
        self._rec = rr.RecordingStream(self.application_id, recording_id=rec_id)
        self._rec.save(self._partial, default_blueprint=blueprint())
        rec = self._rec
        rec.send_recording_name(rec_id)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        x0, x1, y0, y1 = initial.grid.extent_m
        rec.log("world/table", rr.LineStrips3D([[[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]]],
                                                radii=0.002, colors=[_GREY]), static=True)
        rec.log("metrics/emd_mm", rr.SeriesLines(names="EMD (mm)", colors=[_GREEN]), static=True)
        rec.log("metrics/iou", rr.SeriesLines(names="IoU", colors=[_GREEN]), static=True)
        rec.log("metrics/plan_ms", rr.SeriesLines(names="planning time (ms)"), static=True)
        rec.set_time("sweep", sequence=0)
        rec.set_time("motion", sequence=0)
        self._log_map("target", target, wireframe=True)
        self._log_map("current", initial)
        self._log_particles(episode)
        row = episode.initial_row  # the episode's own metrics of the initial map (no second solve)
        rec.log("metrics/emd_mm", rr.Scalars(float(row["emd_mm"])))
        rec.log("metrics/iou", rr.Scalars(float(row["iou"])))

    def on_step(self, episode, step, sweep, current, row, info) -> None:
        import rerun as rr

        rec = self._rec
        if rec is None:
            return
        rec.set_time("sweep", sequence=step)
        rec.set_time("motion", sequence=step * self.motion_poses)
        last = getattr(episode.planner, "last_info", {}) or {}
        if sweep is not None:
            self._log_sweep(sweep, current)
            self._log_candidates(last)
            self._log_spatula(sweep, step)
            rec.set_time("motion", sequence=step * self.motion_poses)
        self._log_edges(last.get("plan"))
        self._log_map("current", current)
        self._log_particles(episode)
        rec.log("metrics/emd_mm", rr.Scalars(float(row["emd_mm"])))
        rec.log("metrics/iou", rr.Scalars(float(row["iou"])))
        rec.log("metrics/plan_ms", rr.Scalars(float(row.get("plan_ms", 0.0))))

    def on_end(self, episode, summary) -> None:
        rec, self._rec = self._rec, None
        if rec is None:
            return
        rec.flush()
        rec.disconnect()
        os.replace(self._partial, self.path)

    # -- helpers ---------------------------------------------------------------------------------

    def _log_map(self, which: str, hm, wireframe: bool = False) -> None:
        import rerun as rr

        h = np.asarray(hm.heights_m, dtype=np.float32)
        # image rows run top to bottom in y, columns along x: the table seen from above
        self._rec.log(f"maps/{which}", rr.DepthImage(np.ascontiguousarray(h.T[::-1, :]), meter=1.0,
                                                     colormap="viridis"))
        centres = hm.grid.centres_m()
        flat = h.ravel()
        occupied = flat > 0
        z = flat[occupied]
        r = hm.grid.resolution_m
        boxes = rr.Boxes3D(
            centers=np.column_stack([centres[occupied], z / 2]),
            half_sizes=np.column_stack([np.full((z.size, 2), r / 2), z / 2]),
            colors=_height_colours(z, float(h.max()) if h.size else 0.0),
            fill_mode=rr.components.FillMode.MajorWireframe if wireframe else rr.components.FillMode.Solid,
        )
        self._rec.log(f"world/heightmap/{which}", boxes)

    def _log_particles(self, episode) -> None:
        import rerun as rr

        get = episode.world.particles_m
        # a point cloud: any row order will do (cheaper on the simulator), unless a subset is drawn,
        # which must be the same grains at every sweep: then in spawn order (asked again once it is
        # known to be needed); worlds written before the argument are asked as before
        ordered = "spawn_order" in inspect.signature(get).parameters
        particles = get(spawn_order=self._subset) if ordered else get()
        if particles is None:
            return
        p = np.asarray(particles, dtype=np.float32).reshape(-1, 3)
        if self.max_particles and p.shape[0] > self.max_particles:
            if ordered and not self._subset:
                self._subset = True
                p = np.asarray(get(spawn_order=True), dtype=np.float32).reshape(-1, 3)
            p = p[:: int(np.ceil(p.shape[0] / self.max_particles))]
        self._rec.log("world/particles", rr.Points3D(p, radii=0.0015, colors=[(194, 164, 110)]))

    def _log_sweep(self, sweep, current) -> None:
        import rerun as rr

        s, e = np.asarray(sweep.start_m), np.asarray(sweep.end_m)
        z = 0.002
        self._rec.log("world/sweep/chosen", rr.Arrows3D(origins=[[*s, z]], vectors=[[*(e - s), 0.0]],
                                                        colors=[_RED], radii=0.003))
        if sweep.length_m > 0:
            n = sweep.direction
            perp = np.array([-n[1], n[0]]) * sweep.width_m / 2
            corners = [s + perp, e + perp, e - perp, s - perp, s + perp]
            self._rec.log("world/sweep/patch", rr.LineStrips3D([[[*c, z] for c in corners]], colors=[_RED],
                                                               radii=0.001))
        else:
            self._rec.log("world/sweep/patch", rr.Clear(recursive=False))
        px = _to_pixels(np.stack([s, e]), current.grid)
        self._rec.log("maps/current/sweep", rr.Arrows2D(origins=[px[0]], vectors=[px[1] - px[0]], colors=[_RED]))

    def _log_candidates(self, last: dict) -> None:
        import rerun as rr

        starts, ends = last.get("candidate_starts_m"), last.get("candidate_ends_m")
        if starts is None or ends is None or len(starts) == 0:
            self._rec.log("world/sweep/candidates", rr.Clear(recursive=False))
            return
        starts, ends = np.asarray(starts, float), np.asarray(ends, float)
        scores = last.get("scores")
        colours = _score_colours(np.asarray(scores, float)) if scores is not None else [_GREY]
        z = np.full((starts.shape[0], 1), 0.001)
        self._rec.log("world/sweep/candidates", rr.Arrows3D(
            origins=np.hstack([starts, z]), vectors=np.hstack([ends - starts, 0 * z]), colors=colours,
            radii=0.001))

    def _log_spatula(self, sweep, step: int) -> None:
        """The blade's ``motion_poses + 1`` poses along the sweep, as one column (one call, not one
        log per pose) on the ``motion`` timeline, at this ``sweep``."""
        import rerun as rr

        s, e = np.asarray(sweep.start_m), np.asarray(sweep.end_m)
        v = e - s
        yaw = float(np.arctan2(v[1], v[0])) if sweep.length_m > 0 else 0.0
        k = np.arange(self.motion_poses + 1)
        along = s[None, :] + (k / self.motion_poses)[:, None] * v[None, :]
        z = sweep.blade_height_m + _BLADE_HEIGHT_M / 2  # a grading sweep holds the blade above the table
        centres = np.column_stack([along, np.full(k.size, z)])
        half = np.tile([_BLADE_THICKNESS_M / 2, sweep.width_m / 2, _BLADE_HEIGHT_M / 2], (k.size, 1))
        self._rec.send_columns(
            "world/spatula",
            indexes=[rr.TimeColumn("sweep", sequence=np.full(k.size, step)),
                     rr.TimeColumn("motion", sequence=(step - 1) * self.motion_poses + k)],
            columns=rr.Boxes3D.columns(
                centers=centres, half_sizes=half,
                rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=yaw)] * k.size,
                colors=np.tile([60, 60, 200], (k.size, 1)).astype(np.uint8)))

    def _log_edges(self, plan) -> None:
        import rerun as rr

        if plan is None or self.top_edges == 0 or len(plan.mass) == 0:
            self._rec.log("world/transport/edges", rr.Clear(recursive=False))
            return
        vec = plan.tgt_xy_m - plan.src_xy_m
        moving = np.flatnonzero(np.linalg.norm(vec, axis=1) > 0)
        order = moving[np.argsort(plan.mass[moving])[::-1][: self.top_edges]]
        if order.size == 0:
            self._rec.log("world/transport/edges", rr.Clear(recursive=False))
            return
        m = plan.mass[order]
        z = np.full((order.size, 1), 0.004)
        self._rec.log("world/transport/edges", rr.Arrows3D(
            origins=np.hstack([plan.src_xy_m[order], z]), vectors=np.hstack([vec[order], 0 * z]),
            radii=0.0005 + 0.004 * m / m.max(), colors=[(255, 170, 0)],
            labels=[f"{x:.3g}" for x in m], show_labels=False))


def _to_pixels(points_m: np.ndarray, grid) -> np.ndarray:
    """Table-frame points (metres) to pixel coordinates of the ``maps/*`` images (x right, y up)."""
    x0, y0 = grid.origin_m
    u = (points_m[:, 0] - x0) / grid.resolution_m
    v = grid.shape[1] - (points_m[:, 1] - y0) / grid.resolution_m
    return np.stack([u, v], axis=1)


def _height_colours(z: np.ndarray, z_max: float) -> np.ndarray:
    t = np.clip(z / z_max, 0, 1) if z_max > 0 else np.zeros_like(z)
    sand_low, sand_high = np.array([230, 210, 160]), np.array([140, 100, 50])
    return (sand_low[None] + t[:, None] * (sand_high - sand_low)[None]).astype(np.uint8)


def _score_colours(scores: np.ndarray) -> np.ndarray:
    """Candidates from grey (worst score) to green (best)."""
    if scores.size == 0:
        return np.zeros((0, 3), np.uint8)
    lo, hi = float(scores.min()), float(scores.max())
    t = (scores - lo) / (hi - lo) if hi > lo else np.ones_like(scores)
    return (np.array(_GREY)[None] + t[:, None] * (np.array(_GREEN) - np.array(_GREY))[None]).astype(np.uint8)
