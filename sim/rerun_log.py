"""Rerun recording of the true world (``--rerun OUT.rrd``; never spawns a viewer).

Imported only when ``--rerun`` is given (rerun-sdk 0.41).  Everything goes to a
``RecordingStream`` saved to a file, on the ``sim_time`` timeline (a duration, seconds of
the sim clock).  Entities (2-D, map frame, metres):

* ``world/map/obstacles``   Boxes2D of the merged static boxes (static)
* ``world/map/goal``, ``world/map/start``  Points2D (static)
* ``world/rover``           Points2D with radius Dr/2, at ``pose_rate_hz`` (sent in columns once a second)
* ``world/rover/trail``     LineStrips2D of the path so far (re-logged each second and at the end)
* ``world/obstacles/NAME``  Points2D with radius Do/2; ``world/obstacles/NAME/route`` static
* ``world/lidar/hits``, ``world/lidar/rays``  Points2D / LineStrips2D per scan (sector minima)
* ``world/contacts``        Points2D where a contact episode starts, plus a TextLog
* ``world/events``          TextLog: failsafe, vehicle StatusText, command acks
"""

from __future__ import annotations

import math

import numpy as np
import rerun as rr

from firmware_iface.messages import CommandAck, ObstacleScan, StatusText


class Recorder:
    def __init__(self, path: str, pose_rate_hz: float = 20.0, trail_period_s: float = 1.0):
        self.path = str(path)
        self.rec = rr.RecordingStream("iaco_sim")
        self.rec.save(self.path)
        self.pose_period = 1.0 / pose_rate_hz
        self.trail_period = trail_period_s
        self._next_pose = 0.0
        self._next_trail = 0.0
        self._trail: list[tuple[float, float]] = []
        self._ncontacts = 0
        self._nfailsafe = 0
        self._last_scan = None
        self._scans: list[tuple] = []       # (t, rover xy, hits (n, 2)) not yet sent
        self._rows: list[tuple] = []        # (t, rover xy, heading strip, obstacle xys) not yet sent

    def _t(self, t_s: float) -> None:
        self.rec.set_time("sim_time", duration=t_s)

    def log_world(self, sim) -> None:
        w = sim.world
        rec = self.rec
        rec.log("world/map/obstacles", rr.Boxes2D(centers=w.box_center, half_sizes=w.box_half,
                                                  colors=[(90, 90, 90)]), static=True)
        rec.log("world/map/goal", rr.Points2D([sim.scenario.goal_xy_m], radii=0.3, colors=[(0, 200, 0)],
                                              labels=["goal"]), static=True)
        rec.log("world/map/start", rr.Points2D([sim.scenario.start_xy_m], radii=0.2, colors=[(0, 120, 255)],
                                               labels=["start"]), static=True)
        for tr in sim.scenario.tracks:
            rec.log(f"world/obstacles/{tr.spec.name}/route",
                    rr.LineStrips2D([tr.route_xy_m], colors=[(255, 150, 0)]), static=True)
        rec.log("world/rover", rr.Points2D.from_fields(radii=w.rover_radius_m, colors=[(30, 80, 230)]), static=True)
        rec.log("world/rover/heading", rr.LineStrips2D.from_fields(colors=[(30, 80, 230)]), static=True)
        rec.log("world/lidar/hits", rr.Points2D.from_fields(radii=0.05, colors=[(255, 200, 0)]), static=True)
        rec.log("world/lidar/rays", rr.LineStrips2D.from_fields(colors=[(255, 230, 120)]), static=True)
        for i, name in enumerate(w.obstacle_names):
            rec.log(f"world/obstacles/{name}", rr.Points2D.from_fields(radii=float(w.obstacle_radius[i]),
                                                                       colors=[(230, 40, 30)], labels=[name]), static=True)
        self.log_step(sim, [], [])

    def log_step(self, sim, contacts, outbox) -> None:
        t = sim.t_s
        st = sim.rover.state
        rec = self.rec
        if t + 1e-9 >= self._next_pose:
            self._next_pose += self.pose_period
            self._trail.append((st.x_m, st.y_m))
            h = (st.x_m + 0.6 * math.cos(st.yaw_rad), st.y_m + 0.6 * math.sin(st.yaw_rad))
            self._rows.append((t, (st.x_m, st.y_m), ((st.x_m, st.y_m), h),
                               [tuple(sim.world.obstacle_xy[i]) for i in range(len(sim.world.obstacle_names))]))
        if t + 1e-9 >= self._next_trail:
            self._next_trail += self.trail_period
            self._flush_rows(sim)
            self._log_trail(t)
        if sim.last_scan is not None and sim.last_scan is not self._last_scan:
            self._last_scan = sim.last_scan
            self._log_scan(t, sim.last_scan, st)
        ep_count = len(sim.truth.collisions)
        if ep_count > self._ncontacts:
            self._t(t)
            new = sim.truth.collisions[self._ncontacts:]
            self._ncontacts = ep_count
            rec.log("world/contacts", rr.Points2D([e["position_xy_m"] for e in new], radii=0.15,
                                                  colors=[(255, 0, 255)]))
            for e in new:
                rec.log("world/contacts/log", rr.TextLog(f"contact with {e['object']} at {e['position_xy_m']}",
                                                         level=rr.TextLogLevel.ERROR))
        nf = len(sim.vehicle.failsafe_events)
        if nf > self._nfailsafe:
            self._nfailsafe = nf
            self._t(t)
            rec.log("world/events", rr.TextLog("failsafe: setpoint timeout", level=rr.TextLogLevel.WARN))
        for m in outbox:
            if isinstance(m, StatusText):
                self._t(t)
                rec.log("world/events", rr.TextLog(f"vehicle: {m.text}", level=rr.TextLogLevel.INFO))
            elif isinstance(m, CommandAck):
                self._t(t)
                rec.log("world/events", rr.TextLog(f"ack {m.kind.value}: {'accepted' if m.accepted else 'rejected'}"
                                                   f"{' (' + m.reason + ')' if m.reason else ''}",
                                                   level=rr.TextLogLevel.DEBUG))

    def _flush_rows(self, sim) -> None:
        """The rover, its heading and the obstacles at ``pose_rate_hz``, and the scans, sent
        to rerun in columns once per trail period (one ``log`` per entity and row was most of
        the sim's logging cost); their radii, colours and labels are static (see
        :meth:`log_world`)."""
        self._flush_scans()
        if not self._rows:
            return
        t, rover, heading, obstacles = zip(*self._rows)
        self._rows = []
        times = [rr.TimeColumn("sim_time", duration=np.array(t))]
        self.rec.send_columns("world/rover", indexes=times, columns=rr.Points2D.columns(positions=np.array(rover)))
        self.rec.send_columns("world/rover/heading", indexes=times,
                              columns=rr.LineStrips2D.columns(strips=np.array(heading)[:, None]))
        for i, name in enumerate(sim.world.obstacle_names):
            self.rec.send_columns(f"world/obstacles/{name}", indexes=times,
                                  columns=rr.Points2D.columns(positions=np.array([o[i] for o in obstacles])))

    def _log_scan(self, t: float, scan: ObstacleScan, st) -> None:
        """Held back and sent in columns with the poses (one ``log`` pair per scan was the
        sim's largest logging cost)."""
        r = np.asarray(scan.ranges_m)
        ang = st.yaw_rad + np.asarray(scan.sector_angles_rad())
        ok = np.isfinite(r)
        pts = np.column_stack([st.x_m + r[ok] * np.cos(ang[ok]), st.y_m + r[ok] * np.sin(ang[ok])])
        self._scans.append((t, (st.x_m, st.y_m), pts))

    def _flush_scans(self) -> None:
        if not self._scans:
            return
        t, origin, pts = zip(*self._scans)
        self._scans = []
        times = [rr.TimeColumn("sim_time", duration=np.array(t))]
        lengths = [len(p) for p in pts]
        hits = np.concatenate(pts).reshape(-1, 2)
        self.rec.send_columns("world/lidar/hits", indexes=times,
                              columns=rr.Points2D.columns(positions=hits).partition(lengths))
        starts = np.repeat(np.asarray(origin, dtype=float).reshape(-1, 2), lengths, axis=0)
        rays = np.stack([starts, hits], axis=1)                     # (n, 2, 2): one strip per ray
        self.rec.send_columns("world/lidar/rays", indexes=times,
                              columns=rr.LineStrips2D.columns(strips=list(rays)).partition(lengths))

    def _log_trail(self, t: float) -> None:
        if len(self._trail) >= 2:
            self._t(t)
            self.rec.log("world/rover/trail", rr.LineStrips2D([np.asarray(self._trail)], colors=[(30, 80, 230)]))

    def close(self, sim) -> None:
        self._flush_rows(sim)
        self._log_trail(sim.t_s)
        self.rec.flush()
        self.rec.disconnect()
