"""Rerun recording of the planner's view of a run (shell: rerun itself runs in a writer
process, :mod:`iaco_onboard.rerun_writer`; this process keeps and batches the rows).

Everything is logged on the ``vehicle_time`` timeline (seconds of the vehicle's clock, from
the stamps that arrived over the link), under the application id and, for an ``iaco-hil``
run, the recording id the sim's recording has too: the viewer merges ``planner.rrd`` with
``sim.rrd`` (``world/...``) into one recording, belief over truth, in step.  Entities are
in the map frame (metres, x east, y north) and drawn north up (the ``planner`` root flips
y for rerun's y-down 2-D views; the map images carry a transform that puts each cell under
its metric box).  A default blueprint comes with the file (:func:`~iaco_onboard.rerun_writer.blueprint`).

Entity paths (summarised in the README; scripts read decisions back from ``planner/decisions``):

===================================  ======================================================
``planner/map/static``               occupancy image of the static map, placed in metres (static)
``planner/map/inflated``             the cells the rover-radius inflation adds, as planned on (static; hidden)
``planner/map/obstacles``            a box per occupied map cell, metres (static; hidden: the image shows them)
``planner/plan/global``              the global path (map-frame polyline, metres)
``planner/plan/active``              the path being followed (global, or with a detour spliced in)
``planner/plan/detour``              the latest local detour; ``planner/plan/retreat`` the latest back-out
``planner/plan/start``, ``.../goal``   markers at the global path's ends
``planner/iaco/convergence/{best,iteration_best,mean}``  IACO path length per iteration (bar charts,
                                     logged at the plan's vehicle time: no timeline of their own)
``planner/iaco/pheromone``           the final pheromone field (max over directions), placed like the map
``planner/rover/pose``               rover position at 10 Hz of vehicle time, ``planner/rover/heading`` an arrow
``planner/rover/trail/<k>``          the path driven (a point every 0.1 s) in segments of a minute of vehicle time,
                                     k = 0, 1, ..., each from where the one before ended; the open one is re-logged
                                     each second and at the end, so at any time the segments show the whole trail
``planner/rover/setpoint/{speed_m_s,yaw_rate_rad_s}``  commanded speed and yaw rate as scalars
``planner/scan/points``              scan returns in the map frame; ``planner/scan/unexplained`` those not on the map
``planner/scan/raw``                 the scan as received (``ranges_m``, body ``angles_rad``) and the pose it was
                                     projected from (``pose_m_rad`` = x, y, yaw): input of ``iaco-replay``;
                                     scan entities also carry a ``scan`` sequence timeline (the order of use)
``planner/tracks/<id>``              tracked obstacles (circle; label says ``coasting`` while predicted unseen),
                                     ``planner/tracks/<id>/route`` predicted route (its straight route, or the
                                     cycle it is predicted round); cleared when the track is dropped
``planner/tracks/log``               each dropped track and why (unseen too long, or seen absent), once one is
``planner/decisions``                every decision and event as a text log entry (JSON payload)
``recording/dropped``                only if the writer fell behind and calls were dropped: how many (WARN, last entry)
===================================  ======================================================

Per-pose and per-scan rows (pose, heading, scans, tracks, setpoints) are held back and sent
with ``send_columns`` about once a second of vehicle time (:meth:`RerunRecorder.flush_due`,
which the runtime calls after a setpoint has gone out; and at close, and before a track is
cleared): one ``log`` call costs 0.1–0.2 ms of Python-side conversion (now the writer's
CPU), and at 50 Hz poses plus 10 Hz scans that was a quarter of the planner's CPU in the HIL
loop.  Their constant radii and colours are logged once, static.
"""

from __future__ import annotations

import enum
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .rerun_writer import APP_ID, COLORS, DRAW_ORDER, PLANNER, TIMELINE, RerunStream, TrailSegments, map_image_transform, north_up

POSE_PERIOD_S = 0.1    # rover/pose and rover/heading: 10 Hz of vehicle time is enough to replay
TRAIL_RELOG_S = 1.0    # the trail's open segment is re-logged this often
TRAIL_SEGMENT_S = 60.0  # vehicle time per trail segment (so a re-log is at most ~600 points, not the whole run)
SETPOINT_BATCH = 50    # setpoints go to rerun in columns of this many (about 1 s at 50 Hz)
SCAN_BATCH = 10        # scans (and the poses and tracks logged with them) per send_columns batch
POSE_COLOR = list(COLORS["rover"])
TRACK_COLOR = list(COLORS["track"])
PLAN_RADIUS_M = {"plan/global": 0.06, "plan/active": 0.12, "plan/detour": 0.12, "plan/retreat": 0.12}
D = DRAW_ORDER


class NullRecorder:
    """The recorder used when no ``--rerun`` is given: does nothing, costs nothing."""

    enabled = False
    dropped_calls = 0

    def __getattr__(self, name: str):
        return lambda *a, **k: None


class RerunRecorder:
    """Writes one ``.rrd`` (and optionally streams to a viewer at ``url``) through a child
    process (:class:`~iaco_onboard.rerun_writer.RerunStream`; ``stream`` replaces it, as
    tests do): this process keeps the rows, batches them and hands each batch over; it
    never imports rerun."""

    enabled = True

    def __init__(self, path: "str | Path | None", url: str | None = None, app_id: str = APP_ID,
                 stream: RerunStream | None = None, recording_id: str | None = None):
        self.stream = stream or RerunStream(app_id, path, url, recording_id=recording_id)
        self._trail = TrailSegments(TRAIL_SEGMENT_S)    # rover/trail/<k>
        self._setpoints: list[tuple[float, float, float]] = []
        self._routes: dict[int, tuple] = {}    # track id -> route last logged
        self._poses: list[tuple[float, float, float, float]] = []     # (t, x, y, yaw) not yet sent
        self._scans: list[tuple] = []                                  # (t, seq, pose, angles, ranges, points, unexplained)
        self._track_rows: dict[int, list[tuple]] = {}                  # id -> [(t, x, y, radius, label)]
        self._route_rows: dict[int, list[tuple]] = {}                  # id -> [(t, route points)]
        self._scan_seq = 0
        self._map_geometry = None   # (size x m, size y m, origin) of the static map, for the pheromone image
        self.stream.call(_send_styles)
        self._last_pose_s = -math.inf
        self._last_trail_s = -math.inf
        self.path = path

    @property
    def dropped_calls(self) -> int:
        """Logging calls dropped so far because the writer fell behind (rows missing from the file)."""
        return self.stream.dropped_calls

    def flush(self) -> None:
        """Send every held-back row now (close does this; so does a track's clear)."""
        self._flush_setpoints()
        self._flush_poses()
        self._flush_scans()
        for tid in set(self._track_rows) | set(self._route_rows):
            self._flush_track(tid)

    def close(self):
        """Send the rest, close (and compact) the file; returns the stream's
        :class:`~iaco_onboard.rerun_writer.RecordingFile` (path and sizes) or None."""
        self.flush()
        seg = self._trail.take(math.inf)
        if seg is not None:
            self.stream.call(_send_trail, None, seg[0], np.asarray(seg[1]))
        return self.stream.close()

    # ---------------------------------------------------------------- content
    def log_map(self, grid, inflated) -> None:
        """The static map as an image placed in metres (each cell under its metric box, north
        up), the cells the inflation adds as a translucent overlay (``inflated`` may be a
        finer grid over the same extent), and a box per occupied cell."""
        free, occ_c = COLORS["map_free"], COLORS["map_occupied"]
        static = np.where(grid.occupied[..., None], np.array(occ_c, np.uint8), np.array(free, np.uint8))
        added = inflated.occupied & ~_resample(grid.occupied, inflated.shape)
        overlay = np.zeros((*inflated.shape, 4), np.uint8)
        overlay[added] = COLORS["map_inflated"]
        images = [("map/static", static, map_image_transform(grid.rows, grid.resolution_m, grid.origin_xy_m)),
                  ("map/inflated", overlay, map_image_transform(inflated.rows, inflated.resolution_m, inflated.origin_xy_m))]
        occ = np.argwhere(grid.occupied)
        centres = grid.cells_center_xy(occ) if len(occ) else None
        self._map_geometry = (*grid.size_m, grid.origin_xy_m)
        self.stream.call(_send_map, images, centres, float(grid.resolution_m))

    def log_plan(self, t_s: float, name: str, waypoints_xy: Sequence[Sequence[float]], result=None) -> None:
        pts = np.asarray(waypoints_xy, dtype=float).reshape(-1, 2)
        curves = []     # (key, iterations, values): the IACO convergence curves
        if result is not None and getattr(result, "history", None):
            it = np.array([int(r.iteration) for r in result.history])
            for key, attr in (("best", "best_so_far"), ("iteration_best", "iteration_best"), ("mean", "iteration_mean")):
                val = np.array([float(getattr(r, attr)) for r in result.history])
                ok = np.isfinite(val)
                if ok.any():
                    curves.append((key, it[ok], val[ok]))
        pher = None if result is None else result.extras.get("pheromone") if result.extras else None
        img = None
        if pher is not None:
            field = np.asarray(pher, dtype=float)
            if field.ndim == 3:
                field = field.max(axis=2)
            span = float(field.max() - field.min()) or 1.0
            img = (((field - field.min()) / span * 255).astype(np.uint8), self._pheromone_transform(field.shape))
        self.stream.call(_send_plan, float(t_s), name, pts, curves, convergence_plot(curves) if curves else None, img)

    def _pheromone_transform(self, shape):
        """The pheromone field's cells over the static map's extent (a planning grid may be
        finer than the map); without a map, one metre per cell from (0, 0)."""
        if self._map_geometry is None:
            return map_image_transform(shape[0], 1.0, (0.0, 0.0))
        _, size_y, origin = self._map_geometry
        return map_image_transform(shape[0], size_y / shape[0], origin)

    def log_pose(self, t_s: float, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Keep the pose at most every POSE_PERIOD_S of vehicle time (telemetry comes at up to
        50 Hz; 10 Hz replays fine); sent in columns with the scans."""
        if t_s - self._last_pose_s < POSE_PERIOD_S - 1e-6:
            return
        self._last_pose_s = t_s
        self._poses.append((float(t_s), float(x_m), float(y_m), float(yaw_rad)))
        self._trail.add(t_s, x_m, y_m)
        if t_s - self._last_trail_s >= TRAIL_RELOG_S - 1e-6:
            self._last_trail_s = t_s
            self._flush_poses()
            seg = self._trail.take(t_s)
            if seg is not None:
                self.stream.call(_send_trail, float(t_s), seg[0], np.asarray(seg[1]))

    def _flush_poses(self) -> None:
        if self._poses:
            self.stream.call(_send_poses, np.array(self._poses))
            self._poses = []

    def log_setpoint(self, t_s: float, speed_m_s: float, yaw_rate_rad_s: float) -> None:
        """Every setpoint, sent to rerun in columns of SETPOINT_BATCH (one ``log`` per
        setpoint cost 0.1 ms, the planner's largest logging cost at 50 Hz)."""
        self._setpoints.append((float(t_s), float(speed_m_s), float(yaw_rate_rad_s)))
        if len(self._setpoints) >= SETPOINT_BATCH:
            self._flush_setpoints()

    def _flush_setpoints(self) -> None:
        if self._setpoints:
            self.stream.call(_send_setpoints, np.array(self._setpoints))
            self._setpoints = []

    def log_scan(self, t_s: float, x_m: float, y_m: float, yaw_rad: float, angles_rad, ranges_m,
                 points_xy: np.ndarray, unexplained_xy: np.ndarray) -> None:
        """One scan as the tracker used it: the scan as received and the pose it was projected
        from (``scan/raw``, :mod:`iaco_onboard.replay` runs the tracker on it again offline),
        its returns in the map frame and those the static map does not explain."""
        self._scans.append((float(t_s), self._scan_seq, (float(x_m), float(y_m), float(yaw_rad)),
                            np.asarray(angles_rad, dtype=float), np.asarray(ranges_m, dtype=float),
                            np.asarray(points_xy, dtype=float).reshape(-1, 2),
                            np.asarray(unexplained_xy, dtype=float).reshape(-1, 2)))
        self._scan_seq += 1

    def flush_due(self) -> None:
        """Send the held-back rows once SCAN_BATCH scans are waiting (the runtime calls this
        after a pose's setpoint has gone out)."""
        if len(self._scans) >= SCAN_BATCH:
            self.flush()

    def _flush_scans(self) -> None:
        if self._scans:
            self.stream.call(_send_scans, list(zip(*self._scans)))
            self._scans = []

    def log_tracks(self, t_s: float, tracks: Sequence[Any], dropped: Sequence[tuple[int, str]] = ()) -> None:
        """Live tracks (label: id, speed, ``coasting`` when predicted unseen); a dropped
        track's entities are cleared and the drop and its reason go to ``tracks/log``."""
        for tr in tracks:
            state = " coasting" if getattr(tr, "coasting", False) else ""
            self._track_rows.setdefault(tr.id, []).append(
                (float(t_s), float(tr.x_m), float(tr.y_m), float(tr.diameter_m) / 2,
                 f"track {tr.id} {tr.speed_m_s:.2f} m/s{state}"))
            route, key = _drawn_route(tr)
            if route is not None and self._routes.get(tr.id) != key:   # logged when it changes
                self._routes[tr.id] = key
                self._route_rows.setdefault(tr.id, []).append((float(t_s), route))
        for tid, why in dropped:
            self._flush_track(tid)      # its rows before its clear
            self._routes.pop(tid, None)
            self.stream.call(_send_drop, float(t_s), tid, why)

    def _flush_track(self, tid: int) -> None:
        rows = self._track_rows.pop(tid, None)
        routes = self._route_rows.pop(tid, None)
        if rows or routes:
            self.stream.call(_send_track, tid, rows, routes)

    def log_decision(self, t_s: float, record: dict, level: str = "INFO") -> None:
        text = record.get("reason") or record.get("text") or ""
        self.stream.call(_send_decision, float(t_s), f"{text} | {json.dumps(record, default=json_default)}", level)


# What the writer process runs (RerunStream.call): fn(rr, rec, *args), in call order.
def _at(rec, t_s: float):
    """``rec`` with its time cursor at ``t_s`` s of vehicle time."""
    rec.set_time(TIMELINE, duration=t_s)
    return rec


def _p(path: str) -> str:
    """An entity path under the planner's root."""
    return f"{PLANNER}/{path}"


def _send_styles(rr, rec) -> None:
    """North up, and the constant radii and colours of the batched entities, once, static."""
    north_up(rr, rec, PLANNER)
    rec.log(_p("rover/pose"), rr.Points2D.from_fields(radii=[0.15], colors=[POSE_COLOR], draw_order=D["rover"]),
            static=True)
    rec.log(_p("rover/heading"), rr.Arrows2D.from_fields(colors=[POSE_COLOR], radii=[0.03], draw_order=D["rover"]),
            static=True)
    rec.log(_p("scan/points"), rr.Points2D.from_fields(radii=[0.05], colors=[COLORS["scan"]], draw_order=D["scan"]),
            static=True)
    rec.log(_p("scan/unexplained"), rr.Points2D.from_fields(radii=[0.08], colors=[COLORS["unexplained"]],
                                                          draw_order=D["scan"]), static=True)
    rec.log(_p("rover/setpoint/speed_m_s"), rr.SeriesLines(colors=[COLORS["plan/active"]], names=["speed (m/s)"]),
            static=True)
    rec.log(_p("rover/setpoint/yaw_rate_rad_s"), rr.SeriesLines(colors=[COLORS["track"]], names=["yaw rate (rad/s)"]),
            static=True)


def _send_map(rr, rec, images, centres, res: float) -> None:
    for name, img, (translation, scale) in images:
        rec.log(_p(name), rr.Transform3D(translation=translation, scale=scale), static=True)
        rec.log(_p(name), rr.Image(img, draw_order=D["map_inflated" if name.endswith("inflated") else "map"]),
                static=True)
    if centres is not None:
        rec.log(_p("map/obstacles"), rr.Boxes2D(centers=centres, half_sizes=[[res / 2, res / 2]] * len(centres),
                                                colors=[COLORS["map_occupied"]]), static=True)


CURVE_COLORS = {"best": COLORS["plan/global"], "iteration_best": COLORS["plan/detour"], "mean": (170, 170, 170)}


def _send_plan(rr, rec, t_s: float, name: str, pts, curves, plot, img) -> None:
    color = COLORS.get(name, (200, 200, 200))
    _at(rec, t_s).log(_p(name), rr.LineStrips2D([pts], colors=[color], radii=[PLAN_RADIUS_M.get(name, 0.06)],
                                                draw_order=D.get(name, D["plan/active"])))
    if name == "plan/global" and len(pts):
        for key, xy in (("start", pts[0]), ("goal", pts[-1])):
            rec.log(_p(f"plan/{key}"), rr.Points2D([xy], radii=[0.3], colors=[COLORS[key]], labels=[key],
                                                        draw_order=D["marker"]))
    if plot is not None:
        for key, it, val in curves:     # the curve, drawn in the plot's frame, and its numbers
            rec.log(_p(f"iaco/convergence/{key}"),
                    rr.LineStrips2D([plot["curves"][key]], colors=[CURVE_COLORS[key]], radii=[0.008]),
                    rr.Points2D([plot["legend_xy"][key]], radii=[0.02], colors=[CURVE_COLORS[key]],
                                labels=[plot["labels"][key]], show_labels=True),
                    rr.AnyValues(iteration=it, path_length_m=val))
        rec.log(_p("iaco/convergence/axes"), rr.LineStrips2D(plot["axes"], colors=[(160, 160, 160)], radii=[0.004]),
                rr.Points2D(plot["tick_xy"], radii=[0.001], labels=plot["tick_labels"], colors=[(200, 200, 200)],
                            show_labels=True))
    if img is not None:
        pixels, (translation, scale) = img
        rec.log(_p("iaco/pheromone"), rr.Transform3D(translation=translation, scale=scale))
        rec.log(_p("iaco/pheromone"), rr.Image(pixels, color_model="L", draw_order=D["map"]))


def _send_trail(rr, rec, t_s: float | None, k: int, trail) -> None:
    """Trail segment ``k`` so far, at ``t_s`` (None: at the time last set, as at close)."""
    (rec if t_s is None else _at(rec, t_s)).log(_p(f"rover/trail/{k}"),
                                                rr.LineStrips2D([trail], colors=[POSE_COLOR], radii=[0.05],
                                                                draw_order=D["trail"]))


def _send_poses(rr, rec, rows) -> None:
    """``rows``: (n, 4) of t, x, y, yaw."""
    times = [rr.TimeColumn(TIMELINE, duration=rows[:, 0])]
    xy = rows[:, 1:3]
    rec.send_columns(_p("rover/pose"), indexes=times, columns=rr.Points2D.columns(positions=xy))
    heading = 0.5 * np.column_stack([np.cos(rows[:, 3]), np.sin(rows[:, 3])])
    rec.send_columns(_p("rover/heading"), indexes=times, columns=rr.Arrows2D.columns(origins=xy, vectors=heading))


def _send_setpoints(rr, rec, rows) -> None:
    """``rows``: (n, 3) of t, speed, yaw rate."""
    times = [rr.TimeColumn(TIMELINE, duration=rows[:, 0])]
    rec.send_columns(_p("rover/setpoint/speed_m_s"), indexes=times, columns=rr.Scalars.columns(scalars=rows[:, 1]))
    rec.send_columns(_p("rover/setpoint/yaw_rate_rad_s"), indexes=times,
                     columns=rr.Scalars.columns(scalars=rows[:, 2]))


def _send_scans(rr, rec, columns) -> None:
    """``columns``: the held-back scans as (t, seq, pose, angles, ranges, points, unexplained) columns."""
    t, seq, pose, angles, ranges, points, unexplained = columns
    times = [rr.TimeColumn(TIMELINE, duration=np.array(t)), rr.TimeColumn("scan", sequence=np.array(seq))]
    lengths = [len(a) for a in angles]
    raw = [*rr.AnyValues.columns(pose_m_rad=np.array(pose).ravel()).partition([3] * len(pose)),
           *rr.AnyValues.columns(angles_rad=np.concatenate(angles), ranges_m=np.concatenate(ranges)).partition(lengths)]
    rec.send_columns(_p("scan/raw"), indexes=times, columns=raw)
    for name, pts in (("scan/points", points), ("scan/unexplained", unexplained)):
        cols = rr.Points2D.columns(positions=np.concatenate(pts)).partition([len(p) for p in pts])
        rec.send_columns(_p(name), indexes=times, columns=cols)


def _drawn_route(tr) -> tuple[tuple | None, tuple | None]:
    """The route drawn for a track and what decides when it is drawn again: its straight
    route (A, B), else the cycle it is predicted round (its corners to 0.25 m: the cycle's
    ends move with the obstacle every scan)."""
    if tr.route is not None:
        route = tuple(map(tuple, tr.route))
        return route, route
    cycle = tuple(map(tuple, getattr(tr, "cycle", ()) or ()))
    if len(cycle) < 3:
        return None, None
    return cycle, tuple((round(x * 4) / 4, round(y * 4) / 4) for x, y in cycle[1:-1])


def _send_track(rr, rec, tid: int, rows, routes) -> None:
    if rows:
        t, x, y, radius, label = zip(*rows)
        rec.send_columns(_p(f"tracks/{tid}"), indexes=[rr.TimeColumn(TIMELINE, duration=np.array(t))],
                         columns=rr.Points2D.columns(positions=np.column_stack([x, y]), radii=np.array(radius),
                                                     labels=list(label), colors=[TRACK_COLOR] * len(t),
                                                     draw_order=[D["track"]] * len(t)))
    if routes:
        t, strips = zip(*routes)
        rec.send_columns(_p(f"tracks/{tid}/route"), indexes=[rr.TimeColumn(TIMELINE, duration=np.array(t))],
                         columns=rr.LineStrips2D.columns(strips=[np.asarray(r) for r in strips],
                                                         colors=[TRACK_COLOR] * len(t), radii=[0.05] * len(t),
                                                         draw_order=[D["track"]] * len(t)))


def _send_drop(rr, rec, t_s: float, tid: int, why: str) -> None:
    _at(rec, t_s).log(_p(f"tracks/{tid}"), rr.Clear(recursive=True))
    rec.log(_p("tracks/log"), rr.TextLog(f"track {tid} dropped: {why}", level="INFO"))


def _send_decision(rr, rec, t_s: float, entry: str, level: str) -> None:
    _at(rec, t_s).log(_p("decisions"), rr.TextLog(entry, level=level))


PLOT_W, PLOT_H = 1.6, 1.0   # the convergence plot's frame (a 2-D view, y up): iterations across, path length up


def convergence_plot(curves) -> dict:
    """The IACO convergence curves as a small line plot in a frame of its own (a time series
    view plots only against the active timeline, and all iterations share one vehicle
    instant, rerun-io/rerun#6828): ``curves`` = [(key, iterations, path lengths m)] ->
    polylines per key, axes, tick positions and labels (iterations across, metres up)."""
    it_max = max(float(it.max()) for _, it, _ in curves) or 1.0
    lo = min(float(v.min()) for _, _, v in curves)
    hi = max(float(v.max()) for _, _, v in curves)
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5

    def xy(it, v):
        return np.column_stack([np.asarray(it, float) / it_max * PLOT_W, (np.asarray(v, float) - lo) / (hi - lo) * PLOT_H])

    names = {"best": "best so far", "iteration_best": "iteration best", "mean": "iteration mean"}
    out = {"curves": {k: xy(it, v) for k, it, v in curves},
           "labels": {k: f"{names.get(k, k)}: {float(v[-1]):.2f} m" for k, _, v in curves},
           "legend_xy": {k: (0.6 * PLOT_W, (0.95 - 0.17 * i) * PLOT_H) for i, (k, _, _) in enumerate(curves)},
           "axes": [np.array([[0.0, PLOT_H], [0.0, 0.0], [PLOT_W, 0.0]])]}
    ticks = [((0.0, 0.0), f"{lo:.2f} m"), ((0.0, PLOT_H), f"{hi:.2f} m"), ((PLOT_W, 0.0), f"iteration {it_max:.0f}"),
             ((PLOT_W / 2, 0.0), f"{it_max / 2:.0f}")]
    out["axes"] += [np.array([[x, y], [x - 0.02, y - 0.02]]) for (x, y), _ in ticks]
    out["tick_xy"] = np.array([[x - 0.03, y - 0.03] for (x, y), _ in ticks])
    out["tick_labels"] = [text for _, text in ticks]
    return out


def _resample(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """``mask`` repeated onto a grid ``shape`` that divides it evenly (a subdivided grid); all
    False otherwise (then the overlay shows every occupied cell of the inflated grid)."""
    if mask.shape == tuple(shape):
        return mask
    fr, fc = shape[0] // mask.shape[0], shape[1] // mask.shape[1]
    if fr * mask.shape[0] != shape[0] or fc * mask.shape[1] != shape[1]:
        return np.zeros(shape, dtype=bool)
    return np.repeat(np.repeat(mask, fr, axis=0), fc, axis=1)


def json_default(o):
    """``json.dumps`` fallback for decision records (numpy scalars/arrays, enums): shared
    by this recorder and the runtime's JSON-lines event log."""
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, enum.Enum):
        return o.value
    return str(o)


ROW_ID = "rerun.controls.RowId"


def read_rrd(path: "str | Path") -> dict[str, list[dict]]:
    """Read an ``.rrd`` back: entity path → list of rows (column name → value), each
    entity's rows in the order they were logged.

    Used by tests and scripts (e.g. to list the decisions of a run); needs rerun-sdk.
    """
    import rerun.chunk as rc

    keyed: dict[str, dict[bytes, dict]] = {}
    for chunk in rc.RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        cols = {name: _pylist(batch.column(name)) for name in batch.schema.names}
        ids = cols.pop(ROW_ID, None) or [bytes([n]) for n in range(batch.num_rows)]
        rows = keyed.setdefault(chunk.entity_path, {})
        for i in range(batch.num_rows):
            # a compacted file may keep one logged row's components in several chunks: join them
            rows.setdefault(ids[i], {}).update({k: v[i] for k, v in cols.items() if v[i] is not None or k not in rows.get(ids[i], {})})
    # in log order (row ids grow with each log call), whatever the chunking
    return {ent: [rows[k] for k in sorted(rows)] for ent, rows in keyed.items()}


def _pylist(column) -> list:
    """A pyarrow column as Python values; timelines (timestamps/durations in ns, which
    Python's datetime cannot hold) come back as integer nanoseconds."""
    import pyarrow as pa

    t = column.type
    if pa.types.is_timestamp(t) or pa.types.is_duration(t):
        column = column.cast(pa.int64())
    return column.to_pylist()


def read_decisions(path: "str | Path") -> list[dict]:
    """The JSON payloads of every ``planner/decisions`` entry in an ``.rrd``, in log order
    (``decisions`` in recordings made before the ``planner/`` root)."""
    rows = read_rrd(path)
    rows = rows.get(f"/{PLANNER}/decisions") or rows.get("/decisions", [])
    out = []
    for row in rows:
        texts = row.get("TextLog:text") or []
        for text in texts if isinstance(texts, list) else [texts]:
            _, _, payload = str(text).partition(" | ")
            try:
                out.append(json.loads(payload))
            except ValueError:
                out.append({"text": text})
    return out
