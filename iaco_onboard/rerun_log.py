"""Rerun recording of the planner's view of a run (shell: rerun itself runs in a writer
process, :mod:`iaco_onboard.rerun_writer`; this process keeps and batches the rows).

Everything is logged on the ``vehicle_time`` timeline (seconds of the vehicle's clock, from
the stamps that arrived over the link), so a replay lines up with the sim's own log.

Entity paths (documented in the README; scripts read decisions back from ``decisions``):

==============================  ==========================================================
``map/static``                  occupancy image of the static map (static)
``map/inflated``                the map inflated by the rover radius, as planned on (static)
``plan/global``                 the global path (map-frame polyline, metres)
``plan/active``                 the path being followed (global, or with a detour spliced in)
``plan/detour``                 the latest local detour
``plan/convergence/{best,iteration_best,mean}``  IACO convergence curve on ``iteration``
``plan/pheromone``              the final pheromone field (max over directions) as an image
``rover/pose``                  rover position at 10 Hz of vehicle time, ``rover/heading`` an arrow
``rover/trail/<k>``             the path driven (a point every 0.1 s) in segments of a minute of vehicle time,
                                k = 0, 1, ..., each from where the one before ended; the open one is re-logged
                                each second and at the end, so at any time the segments show the whole trail
``rover/setpoint``              commanded speed (m/s) and yaw rate (rad/s) as scalars
``scan/points``                 scan returns in the map frame; ``scan/unexplained`` those not on the static map
``scan/raw``                    the scan as received (``ranges_m``, body ``angles_rad``) and the pose it was
                                projected from (``pose_m_rad`` = x, y, yaw): input of ``iaco-replay``;
                                scan entities also carry a ``scan`` sequence timeline (the order of use)
``tracks/<id>``                 tracked obstacles (circle; label says ``coasting`` while predicted unseen),
                                ``tracks/<id>/route`` predicted route; cleared when the track is dropped
``tracks/log``                  each dropped track and why (unseen too long, or seen absent)
``executive/intersections``     intersection points of the latest non-trivial decision
``decisions``                   every decision and event as a text log entry (JSON payload)
``recording/dropped``           only if the writer fell behind and calls were dropped: how many (WARN, last entry)
==============================  ==========================================================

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

from .rerun_writer import RerunStream, TrailSegments

POSE_PERIOD_S = 0.1    # rover/pose and rover/heading: 10 Hz of vehicle time is enough to replay
TRAIL_RELOG_S = 1.0    # the trail's open segment is re-logged this often
TRAIL_SEGMENT_S = 60.0  # vehicle time per trail segment (so a re-log is at most ~600 points, not the whole run)
SETPOINT_BATCH = 50    # setpoints go to rerun in columns of this many (about 1 s at 50 Hz)
SCAN_BATCH = 10        # scans (and the poses and tracks logged with them) per send_columns batch
POSE_COLOR = [0, 160, 255]
TRACK_COLOR = [255, 0, 180]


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

    def __init__(self, path: "str | Path | None", url: str | None = None, app_id: str = "iaco-onboard",
                 stream: RerunStream | None = None):
        self.stream = stream or RerunStream(app_id, path, url)
        self._trail = TrailSegments(TRAIL_SEGMENT_S)    # rover/trail/<k>
        self._setpoints: list[tuple[float, float, float]] = []
        self._routes: dict[int, tuple] = {}    # track id -> route last logged
        self._poses: list[tuple[float, float, float, float]] = []     # (t, x, y, yaw) not yet sent
        self._scans: list[tuple] = []                                  # (t, seq, pose, angles, ranges, points, unexplained)
        self._track_rows: dict[int, list[tuple]] = {}                  # id -> [(t, x, y, radius, label)]
        self._route_rows: dict[int, list[tuple]] = {}                  # id -> [(t, route points)]
        self._scan_seq = 0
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

    def close(self) -> None:
        self.flush()
        seg = self._trail.take(math.inf)
        if seg is not None:
            self.stream.call(_send_trail, None, seg[0], np.asarray(seg[1]))
        self.stream.close()

    # ---------------------------------------------------------------- content
    def log_map(self, grid, inflated) -> None:
        images = [(name, np.where(g.occupied, 0, 255).astype(np.uint8))
                  for name, g in (("map/static", grid), ("map/inflated", inflated))]
        # map-frame boxes of obstacles as well, so paths overlay in metres
        occ = np.argwhere(grid.occupied)
        centres = grid.cells_center_xy(occ) if len(occ) else None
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
            img = ((field - field.min()) / span * 255).astype(np.uint8)
        self.stream.call(_send_plan, float(t_s), name, pts, curves, img)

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
            route = None if tr.route is None else tuple(map(tuple, tr.route))
            if route is not None and self._routes.get(tr.id) != route:   # logged when it changes
                self._routes[tr.id] = route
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
        pts = record.get("intersection_points_xy")
        self.stream.call(_send_decision, float(t_s), f"{text} | {json.dumps(record, default=json_default)}", level,
                         np.asarray(pts, dtype=float).reshape(-1, 2) if pts else None)


# What the writer process runs (RerunStream.call): fn(rr, rec, *args), in call order.
def _at(rec, t_s: float):
    """``rec`` with its time cursor at ``t_s`` s of vehicle time."""
    rec.set_time("vehicle_time", duration=t_s)
    return rec


def _send_styles(rr, rec) -> None:
    """The constant radii and colours of the batched entities, once, static."""
    rec.log("rover/pose", rr.Points2D.from_fields(radii=[0.15], colors=[POSE_COLOR]), static=True)
    rec.log("scan/points", rr.Points2D.from_fields(radii=[0.05], colors=[[180, 180, 180]]), static=True)
    rec.log("scan/unexplained", rr.Points2D.from_fields(radii=[0.08], colors=[[255, 60, 60]]), static=True)


def _send_map(rr, rec, images, centres, res: float) -> None:
    for name, img in images:
        rec.log(name, rr.Image(img), static=True)
    if centres is not None:
        rec.log("map/obstacles", rr.Boxes2D(centers=centres, half_sizes=[[res / 2, res / 2]] * len(centres),
                                            colors=[[60, 60, 60]]), static=True)


def _send_plan(rr, rec, t_s: float, name: str, pts, curves, img) -> None:
    color = {"plan/global": [40, 120, 255], "plan/detour": [255, 140, 0], "plan/active": [0, 200, 120]}.get(name, [200, 200, 200])
    _at(rec, t_s).log(name, rr.LineStrips2D([pts], colors=[color]))
    for key, it, val in curves:   # one column per curve (300 single-row logs took ~30 ms)
        rec.send_columns(f"{name}/convergence/{key}",
                         indexes=[rr.TimeColumn("iteration", sequence=it),
                                  rr.TimeColumn("vehicle_time", duration=np.full(len(it), t_s))],
                         columns=rr.Scalars.columns(scalars=val))
    if img is not None:
        rec.log(f"{name}/pheromone", rr.Image(img))


def _send_trail(rr, rec, t_s: float | None, k: int, trail) -> None:
    """Trail segment ``k`` so far, at ``t_s`` (None: at the time last set, as at close)."""
    (rec if t_s is None else _at(rec, t_s)).log(f"rover/trail/{k}", rr.LineStrips2D([trail], colors=[POSE_COLOR]))


def _send_poses(rr, rec, rows) -> None:
    """``rows``: (n, 4) of t, x, y, yaw."""
    times = [rr.TimeColumn("vehicle_time", duration=rows[:, 0])]
    xy = rows[:, 1:3]
    rec.send_columns("rover/pose", indexes=times, columns=rr.Points2D.columns(positions=xy))
    heading = 0.5 * np.column_stack([np.cos(rows[:, 3]), np.sin(rows[:, 3])])
    rec.send_columns("rover/heading", indexes=times, columns=rr.Arrows2D.columns(origins=xy, vectors=heading))


def _send_setpoints(rr, rec, rows) -> None:
    """``rows``: (n, 3) of t, speed, yaw rate."""
    times = [rr.TimeColumn("vehicle_time", duration=rows[:, 0])]
    rec.send_columns("rover/setpoint/speed_m_s", indexes=times, columns=rr.Scalars.columns(scalars=rows[:, 1]))
    rec.send_columns("rover/setpoint/yaw_rate_rad_s", indexes=times, columns=rr.Scalars.columns(scalars=rows[:, 2]))


def _send_scans(rr, rec, columns) -> None:
    """``columns``: the held-back scans as (t, seq, pose, angles, ranges, points, unexplained) columns."""
    t, seq, pose, angles, ranges, points, unexplained = columns
    times = [rr.TimeColumn("vehicle_time", duration=np.array(t)), rr.TimeColumn("scan", sequence=np.array(seq))]
    lengths = [len(a) for a in angles]
    raw = [*rr.AnyValues.columns(pose_m_rad=np.array(pose).ravel()).partition([3] * len(pose)),
           *rr.AnyValues.columns(angles_rad=np.concatenate(angles), ranges_m=np.concatenate(ranges)).partition(lengths)]
    rec.send_columns("scan/raw", indexes=times, columns=raw)
    for name, pts in (("scan/points", points), ("scan/unexplained", unexplained)):
        cols = rr.Points2D.columns(positions=np.concatenate(pts)).partition([len(p) for p in pts])
        rec.send_columns(name, indexes=times, columns=cols)


def _send_track(rr, rec, tid: int, rows, routes) -> None:
    if rows:
        t, x, y, radius, label = zip(*rows)
        rec.send_columns(f"tracks/{tid}", indexes=[rr.TimeColumn("vehicle_time", duration=np.array(t))],
                         columns=rr.Points2D.columns(positions=np.column_stack([x, y]), radii=np.array(radius),
                                                     labels=list(label), colors=[TRACK_COLOR] * len(t)))
    if routes:
        t, strips = zip(*routes)
        rec.send_columns(f"tracks/{tid}/route", indexes=[rr.TimeColumn("vehicle_time", duration=np.array(t))],
                         columns=rr.LineStrips2D.columns(strips=[np.asarray(r) for r in strips],
                                                         colors=[TRACK_COLOR] * len(t)))


def _send_drop(rr, rec, t_s: float, tid: int, why: str) -> None:
    _at(rec, t_s).log(f"tracks/{tid}", rr.Clear(recursive=True))
    rec.log("tracks/log", rr.TextLog(f"track {tid} dropped: {why}", level="INFO"))


def _send_decision(rr, rec, t_s: float, entry: str, level: str, pts) -> None:
    _at(rec, t_s).log("decisions", rr.TextLog(entry, level=level))
    if pts is not None:
        rec.log("executive/intersections", rr.Points2D(pts, radii=[0.3], colors=[[255, 200, 0]]))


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


def read_rrd(path: "str | Path") -> dict[str, list[dict]]:
    """Read an ``.rrd`` back: entity path → list of rows (column name → value).

    Used by tests and scripts (e.g. to list the decisions of a run); needs rerun-sdk.
    """
    import rerun.chunk as rc

    out: dict[str, list[dict]] = {}
    for chunk in rc.RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        cols = {name: _pylist(batch.column(name)) for name in batch.schema.names}
        n = batch.num_rows
        rows = out.setdefault(chunk.entity_path, [])
        for i in range(n):
            rows.append({k: v[i] for k, v in cols.items() if k != "rerun.controls.RowId"})
    return out


def _pylist(column) -> list:
    """A pyarrow column as Python values; timelines (timestamps/durations in ns, which
    Python's datetime cannot hold) come back as integer nanoseconds."""
    import pyarrow as pa

    t = column.type
    if pa.types.is_timestamp(t) or pa.types.is_duration(t):
        column = column.cast(pa.int64())
    return column.to_pylist()


def read_decisions(path: "str | Path") -> list[dict]:
    """The JSON payloads of every ``decisions`` entry in an ``.rrd``, in log order."""
    rows = read_rrd(path).get("/decisions", [])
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
