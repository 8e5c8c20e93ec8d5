"""The paper's collision cases (Li & Wang 2020, Section 3.2.2) for one motion hypothesis.

Per motion hypothesis of a track (:class:`.prediction.Hypothesis`), against the path (:class:`.scene.Scene`):

* **Case 1** no shared cell of R_s and DO_s (:func:`.geometry.find_intersections`) → CONTINUE.
* **Case 2** only crossings → each gets the side-collision test (:func:`side_collision`):
  ``L_RC`` is the path length (m) from the rover to C, ``T_RC = L_RC / V_R`` (Eq 2),
  ``L_DOC = V_DO T_RC`` (Eq 3), the obstacle's position after ``T_RC`` on its reciprocating
  route by Eq 4's folding, ``C_DOC`` its distance to C; collision when
  ``C_DOC <= (Dr + Do) / 2``.  Beyond the paper (the window test): the rover
  occupies C's clearance disc for ``(Dr + Do) / V_R`` s, so it also collides when the
  obstacle comes within the clearance of C at any time in ``[T_RC - w, T_RC + w]``,
  ``w = (Dr + Do) / (2 V_R)``; and the **passage test**: both motions sampled over the
  rover's passage of the route's band (:func:`.geometry.band_interval`), the rover driving
  as the follower does (:mod:`.rover`) either on at V_R now or setting off from standstill,
  collide when they come within ``clearance + passage_margin_m``.  Inside the band only the
  passage counts (stopping there is the worst option).  On a collision the rover WAITs
  ``T_RW = max(Dr / V_R, Do / V_DO)`` (Eq 5, :func:`eq5_wait_s`), decided while it can
  still stop outside the band (``s_in <= stop_distance(V_R) + V_R SIM_STEP_S``) or when
  ``T_RC <= side_act_within_s``.
* **Case 3** at least one stretch C1..C2 → the frontal test (:func:`frontal_collision`):
  both predicted motions (the rover uniform at V_R, Hypothesis 2) sampled every
  ``SIM_STEP_S`` while the rover is within the clearance of the stretch.  No sample within
  the clearance → (a) when the obstacle stays clear of C2 until the rover has passed it,
  else (b).  The first sample within it with the two moving in opposite directions is (c),
  a frontal collision → DETOUR on a local sub-goal path (:mod:`.detour`), when the meeting
  is within ``detour_act_within_s``.  Crossings of the same track still get the Case 2 test;
  the most restrictive wins.

Beyond the paper: an obstacle already within the clearance ahead → STOP (re-evaluated
every scan); a track seen for less than ``MIN_TRACK_AGE_S`` counts only for that STOP; a
*stationary* track (slower than ``MIN_OBSTACLE_SPEED_M_S``, seen for
``MIN_STATIONARY_AGE_S``) within the clearance of the path, or beyond it while the safety
gate holds the rover for its body, is a new static obstacle → DETOUR round it
(:func:`stationary_obstacle`); a (c) conflict with a track not yet seen to
turn at all (no route, only its velocity), while the track is younger than
``detour_learn_s`` and the meeting more than ``side_act_within_s`` away, is a WAIT (a detour
round a straight-on guess keeps off neither where the obstacle came from nor where it
turns; with one turn seen the route is Hypothesis 4's, its other end guessed out to the
static map, and a detour keeps off it and beyond); a conflict with the obstacle moving the
*same* way → WAIT T_RW (follow at a distance); a track ahead moving the same way whose
route is not seen end to end is not followed onto its line (test ``"follow"``).
No free sub-goal or no detour → WAIT (the reason says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from ..safety import Action
from .decision import Decision, most_restrictive
from .geometry import XY, Intersection, band_interval, find_intersections, in_band
from .params import MIN_TRACK_AGE_S, SIM_STEP_S
from .prediction import Hypothesis, ObstacleMotion
from .rover import passage_min_distance
from .scene import Scene

#: A track that looks stationary is one only once followed this long (s).
MIN_STATIONARY_AGE_S = 1.0
#: An unlearned route a track ahead came along is taken to reach this far (m) behind it.
UNLEARNED_ROUTE_BEHIND_M = 10.0


def eq5_wait_s(rover_diameter_m: float, v_r: float, do_m: float, obstacle_speed_m_s: float) -> float:
    """Eq 5: the rover waits ``T_RW = max(Dr / V_R, Do / V_DO)`` s (a standing obstacle:
    Dr / V_R)."""
    return max(rover_diameter_m / v_r, do_m / obstacle_speed_m_s if obstacle_speed_m_s > 0 else 0.0)


@dataclass(frozen=True)
class Obstacle:
    """One motion hypothesis as the per-track tests see it: the hypothesis, its motion,
    Do (m), the clearance ``(Dr + Do) / 2`` (m) and the swept routes of the track's other
    hypotheses (a detour keeps off them too)."""

    hyp: Hypothesis
    motion: ObstacleMotion
    do_m: float
    clearance_m: float
    siblings: tuple[tuple[XY, XY], ...] = ()


#: ``detour(scene, obstacle, s_end_m, block_cells) -> (plan | None, why)``; a plan is
#: (waypoints, rejoin index, sub-goal, planning time s) (:meth:`.detour.Detours.plan`).
DetourFn = Callable[[Scene, Obstacle, float, tuple], tuple]


def evaluate_hypothesis(sc: Scene, hyp: Hypothesis, detour: DetourFn, siblings: tuple = ()) -> Decision:
    """One motion hypothesis against the path: the clearance STOP, then Case 1, 2 or 3
    (module docstring); ``siblings`` the swept routes of the track's other hypotheses,
    which a detour keeps off too."""
    p, now, rover, poly, rs, grid = sc.params, sc.now_s, sc.rover, sc.poly, sc.path_cells, sc.grid
    tid = hyp.track_id
    do = p.obstacle_diameter_m(hyp.diameter_m)
    clr = p.clearance_m(do)
    at = sc.at
    # already too close, ahead of us: STOP (re-evaluated every scan)
    off = np.array([hyp.xy[0] - rover[0], hyp.xy[1] - rover[1]])
    d_now = float(np.hypot(*off))
    tan0 = poly.tangent_at(0.0)[0]
    if d_now <= clr and float(np.dot(off, tan0)) > 0:
        return Decision(Action.STOP, 0, f"track {tid} is {d_now:.2f} m ahead, inside the {clr:.2f} m "
                        f"clearance: stop at {at}", now, tid, t_rc_s=0.0, test="clearance")
    if hyp.followed_s < MIN_TRACK_AGE_S:
        return Decision(Action.CONTINUE, 0, f"track {tid} is too new to predict: continue, re-checked "
                        "every scan", now, tid, test="young")
    motion = hyp.motion
    ob = Obstacle(hyp, motion, do, clr, siblings)
    if motion.kind == "stationary" and hyp.followed_s < MIN_STATIONARY_AGE_S:
        return Decision(Action.CONTINUE, 0, f"track {tid} looks stationary but is too new to tell: continue, "
                        "re-checked every scan", now, tid, test="young")
    if motion.kind == "stationary":
        return stationary_obstacle(sc, ob, detour)
    inters = sorted((it for a, b, u0 in motion.legs() for it in find_intersections(grid, poly, a, b, rs, u0)),
                    key=lambda it: it.s_start_m)
    if not inters:
        return Decision(Action.CONTINUE, 1, f"no intersection with track {tid}'s {motion.kind} route: continue",
                        now, tid, test="none")
    case = 3 if any(i.kind == "along" for i in inters) else 2
    ds = []
    for it in inters:
        if it.kind == "crossing":
            ds.append(side_collision(sc, ob, it))
        else:
            ds.append(frontal_collision(sc, ob, it, detour))
    best = most_restrictive(ds)
    return best if best.action is not Action.CONTINUE else replace(best, case=case)

def side_collision(sc: Scene, ob: Obstacle, it: Intersection) -> Decision:
    """Case 2 at crossing ``it``: Eqs 2–4 at T_RC, the window and passage tests, Eq 5 wait
    before the band."""
    p, now, poly, grid, v_r, at = sc.params, sc.now_s, sc.poly, sc.grid, sc.v_r, sc.at
    hyp, motion, do, clr = ob.hyp, ob.motion, ob.do_m, ob.clearance_m
    c = np.asarray(it.c_xy[0])
    c_cell = grid.xy_to_cell(*c)
    c_num = (grid.cell_number(c_cell),) if grid.in_bounds(c_cell) else ()
    l_rc = it.s_start_m                              # path length to C
    t_rc = l_rc / v_r                                # Eq 2
    l_doc = motion.speed_m_s * t_rc                  # Eq 3
    pos = motion.positions(t_rc)[0]                  # Eq 4 folding inside positions()
    c_doc = float(np.hypot(*(pos - c)))
    t_obs = motion.time_to_u(it.u_start_m)
    hit, test = c_doc <= clr, "instant"
    if not hit:
        w = clr / v_r
        n = max(3, int(math.ceil(2 * w / SIM_STEP_S)) + 1)
        ts = np.linspace(max(0.0, t_rc - w), t_rc + w, n)
        dmin = float(np.min(np.hypot(*(motion.positions(ts) - c[None, :]).T)))
        if dmin <= clr:
            hit, test = True, "window"
    band = p.band_m(clr)
    s_in, s_out = band_interval(poly, *(it.route_leg or (motion.a, motion.b)), band, l_rc)
    pass_hit = any(passage_min_distance(poly, motion, s_in, s_out, sc.drive(v0), SIM_STEP_S)
                   <= clr + p.passage_margin_m for v0 in (v_r, 0.0))   # on at V_R, or from standstill
    inside = s_in <= 0.0
    if inside:
        # in the band a stop is the worst place to be: only the passage itself counts
        # (with the joint test on, it decides: on, or back out of the band)
        hit, test = pass_hit, "passage"
    elif not hit and pass_hit:
        hit, test = True, "passage"
    cells = tuple(grid.cell_number(x) for x in it.cells if grid.in_bounds(x))
    common = dict(stamp_s=now, track_id=hyp.track_id, conflict_cells=c_num, intersection_cells=cells,
                  intersection_xy=(tuple(map(float, c)),), l_rc_m=l_rc, t_rc_s=t_rc,
                  t_obstacle_s=t_obs if math.isfinite(t_obs) else None, l_doc_m=l_doc, c_doc_m=c_doc, test=test)
    cname = f"cell {c_num[0]}" if c_num else "C"
    if not hit:
        if inside:
            return Decision(Action.CONTINUE, 2, f"inside track {hyp.track_id}'s {band:.2f} m band at {cname}: "
                            "the passage clears it, continue (never stop in the band)", **common)
        return Decision(Action.CONTINUE, 2, f"no side collision with track {hyp.track_id} at {cname}: C_DOC "
                        f"{c_doc:.2f} m > {clr:.2f} m: continue", **common)
    # act while the rover can still stop outside the band (clearance + margin from the route)
    d_act = p.stop_distance_m(v_r) + v_r * SIM_STEP_S
    if s_in > d_act and t_rc > p.side_act_within_s:
        return Decision(Action.CONTINUE, 2, f"side collision with track {hyp.track_id} predicted at {cname} in "
                        f"{t_rc:.1f} s ({test} test): continue, re-checked every scan "
                        f"({s_in:.2f} m to the {band:.2f} m band)", **common)
    t_rw = eq5_wait_s(p.rover_diameter_m, v_r, do, motion.speed_m_s)
    where = f"{s_in:.2f} m before the route's {band:.2f} m band" if s_in > 0 else "inside the route's band"
    return Decision(Action.WAIT, 2, f"side collision with track {hyp.track_id} at {cname} ({test} test, C_DOC "
                    f"{c_doc:.2f} m, clearance {clr:.2f} m): wait {t_rw:.1f} s at {at}, {where}",
                    wait_s=t_rw, **common)

def frontal_collision(sc: Scene, ob: Obstacle, it: Intersection, detour: DetourFn) -> Decision:
    """Case 3 on stretch ``it``: sample both motions over the rover's passage of C1..C2,
    tests (a)–(c)."""
    p, now, poly, grid, v_r, at = sc.params, sc.now_s, sc.poly, sc.grid, sc.v_r, sc.at
    hyp, motion, do, clr = ob.hyp, ob.motion, ob.do_m, ob.clearance_m
    s1, s2 = it.s_start_m, it.s_end_m
    t_in = max(0.0, (s1 - clr) / v_r)
    t_out = (s2 + clr) / v_r
    ts = np.arange(t_in, t_out + SIM_STEP_S, SIM_STEP_S)
    rov = poly.point_at(v_r * ts)
    obs = motion.positions(ts)
    d = np.hypot(*(rov - obs).T)
    c1_cell, c2_cell = grid.xy_to_cell(*it.c_xy[0]), grid.xy_to_cell(*it.c_xy[1])
    nums = tuple(grid.cell_number(x) for x in (c1_cell, c2_cell) if grid.in_bounds(x))
    cells = tuple(grid.cell_number(x) for x in it.cells if grid.in_bounds(x))
    t2 = s2 / v_r
    c2 = np.asarray(it.c_xy[1])
    t_obs_c2 = motion.time_to_u(it.u_end_m)
    common = dict(stamp_s=now, track_id=hyp.track_id, conflict_cells=nums, intersection_cells=cells,
                  intersection_xy=it.c_xy, l_rc_m=s1,
                  t_obstacle_s=t_obs_c2 if math.isfinite(t_obs_c2) else None)
    span = f"cells {nums[0]}..{nums[-1]}" if nums else "C1..C2"
    hits = np.nonzero(d <= clr)[0]
    if len(hits) == 0:
        tt = np.arange(0.0, t2 + SIM_STEP_S, SIM_STEP_S)
        clear_of_c2 = bool(np.all(np.hypot(*(motion.positions(tt) - c2[None, :]).T) > clr))
        test = "(a)" if clear_of_c2 else "(b)"
        why = ("the rover passes C2 before the obstacle reaches it" if clear_of_c2
               else "the obstacle has left past C2 before the rover gets there")
        if test == "(b)":
            learn = _follow_unlearned(sc, ob, s1, span, common)
            if learn is not None:
                return learn
        return Decision(Action.CONTINUE, 3, f"no frontal collision with track {hyp.track_id} on {span}: {test} {why}: continue",
                        t_rc_s=t2, c_doc_m=float(d.min()) if len(d) else None, test=test, **common)
    k = int(hits[0])
    t_meet = float(ts[k])
    s_meet = v_r * t_meet
    rel = float(np.dot(poly.tangent_at(s_meet)[0], motion.velocities(t_meet)[0]))
    common.update(t_rc_s=t_meet, c_doc_m=float(d[k]), l_doc_m=motion.speed_m_s * t_meet)
    t_rw = eq5_wait_s(p.rover_diameter_m, v_r, do, motion.speed_m_s)
    if rel >= 0:  # beyond the paper: it moves our way ahead of us — follow by waiting
        learn = _follow_unlearned(sc, ob, s1, span, common)
        if learn is not None:
            return learn
        if t_meet > p.side_act_within_s:
            return Decision(Action.CONTINUE, 3, f"track {hyp.track_id} ahead on {span} moving the same way, closing in "
                            f"{t_meet:.1f} s: continue, re-checked every scan", test="same-direction", **common)
        return Decision(Action.WAIT, 3, f"track {hyp.track_id} ahead on {span} moving the same way: wait "
                        f"{t_rw:.1f} s at {at} to keep the clearance", wait_s=t_rw, test="same-direction", **common)
    if t_meet > p.detour_act_within_s:
        return Decision(Action.CONTINUE, 3, f"frontal collision with track {hyp.track_id} predicted on {span} in "
                        f"{t_meet:.1f} s: continue, re-checked every scan", test="(c)", **common)
    if (hyp.turning_points < 1 and t_meet > p.side_act_within_s
            and hyp.followed_s < p.detour_learn_s):
        # beyond the paper: a track never seen to turn has no route yet, only a straight-on
        # guess: wait (the rover is still far from the meeting) until it turns, or detour_learn_s
        return Decision(Action.WAIT, 3, f"frontal collision with track {hyp.track_id} on {span} in {t_meet:.1f} s: "
                        f"it has not been seen to turn yet: wait {t_rw:.1f} s at {at} before planning a "
                        "detour", wait_s=t_rw, test="(c)", **common)
    return detour_or_wait(sc, ob, detour, s2, t_rw, f"frontal collision with track {hyp.track_id} on {span} in "
                          f"{t_meet:.1f} s", 3, "(c)", common, block_cells=it.cells)

def _follow_unlearned(sc: Scene, ob: Obstacle, s1: float, span: str, common: dict) -> Decision | None:
    """Beyond the paper: a track ahead on the path moving the same way (Case 3 (b), or
    closing in from behind it) whose route has not been seen to turn at both ends may
    turn back at any moment, and then meets a rover following it along its route
    head-on, too close to back out of the band (an obstacle turning at a route end
    just ahead of the rover).  The rover does not enter the band (clearance +
    ``wait_margin_m``) of the line it has come along (behind it, up to
    ``UNLEARNED_ROUTE_BEHIND_M``) until both ends are seen or the track is ``detour_learn_s``
    old: a WAIT once within stopping distance of the band, as a head-on detour waits to
    learn the route.  None when that does not apply
    (learned, old, or the rover in that band already)."""
    p, poly, v_r, at = sc.params, sc.poly, sc.v_r, sc.at
    hyp, motion, do, clr = ob.hyp, ob.motion, ob.do_m, ob.clearance_m
    if (hyp.turning_points >= 2
            or hyp.followed_s >= p.detour_learn_s or motion.speed_m_s <= 0):
        return None
    here = np.asarray(motion.positions(0.0)[0])
    u = np.asarray(motion.velocities(0.0)[0]) / motion.speed_m_s
    behind = here - UNLEARNED_ROUTE_BEHIND_M * u
    ss = np.arange(0.0, min(max(s1, 0.0), poly.total) + 0.05, 0.05)
    inside = in_band(poly.point_at(ss), tuple(behind), tuple(here), p.band_m(clr))
    if not np.any(inside) or inside[0]:
        return None
    s_band = float(ss[int(np.argmax(inside))])
    t_rw = eq5_wait_s(p.rover_diameter_m, v_r, do, motion.speed_m_s)
    d_act = p.stop_distance_m(v_r) + v_r * SIM_STEP_S
    if s_band > d_act:
        return Decision(Action.CONTINUE, 3, f"track {hyp.track_id} ahead on {span} moving the same way, its route not "
                        f"seen end to end: continue, re-checked every scan ({s_band:.2f} m to the band of "
                        "its line)", test="follow", **common)
    return Decision(Action.WAIT, 3, f"track {hyp.track_id} ahead on {span} moving the same way: its route is not seen "
                    f"end to end yet (it may turn back on the path): wait {t_rw:.1f} s at {at}, {s_band:.2f} m "
                    "before the band of its line", wait_s=t_rw, test="follow", **common)

def stationary_obstacle(sc: Scene, ob: Obstacle, detour: DetourFn) -> Decision:
    """Beyond the paper: a parked obstacle near the path is a new static obstacle.  It blocks
    the path within the clearance of it, and also beyond when the safety gate holds the
    rover for a return on its body (``Scene.gate_stop_xy`` within Do / 2 of its centre):
    the gate's stop corridor is wider than the clearance, and would hold the rover there
    for as long as the obstacle stays."""
    p, now, poly, grid, v_r = sc.params, sc.now_s, sc.poly, sc.grid, sc.v_r
    hyp, motion, clr = ob.hyp, ob.motion, ob.clearance_m
    s, dist = poly.project(motion.a)
    gate = sc.gate_stop_xy
    held = gate is not None and math.dist(gate, motion.a) <= 0.5 * ob.do_m
    if dist > clr and not held:
        return Decision(Action.CONTINUE, 1, f"stationary track {hyp.track_id} is {dist:.2f} m from the path: continue",
                        now, hyp.track_id, test="stationary")
    t = s / v_r
    cell = grid.xy_to_cell(*motion.a)
    nums = (grid.cell_number(cell),) if grid.in_bounds(cell) else ()
    common = dict(stamp_s=now, track_id=hyp.track_id, conflict_cells=nums, intersection_cells=nums,
                  intersection_xy=(motion.a,), l_rc_m=s, t_rc_s=t, c_doc_m=dist)
    if t > p.detour_act_within_s:
        return Decision(Action.CONTINUE, 0, f"stationary track {hyp.track_id} on the path in {t:.1f} s: continue, "
                        "re-checked every scan", test="stationary", **common)
    t_rw = p.rover_diameter_m / v_r
    what = (f"stationary track {hyp.track_id} blocks the path {dist:.2f} m from it" if dist <= clr else
            f"stationary track {hyp.track_id} {dist:.2f} m from the path holds the rover at the safety gate")
    return detour_or_wait(sc, ob, detour, s, t_rw, what, 0, "stationary", common)

def detour_or_wait(sc: Scene, ob: Obstacle, detour: DetourFn, s_end: float, t_rw: float, what: str, case: int,
                   test: str, common: dict, block_cells=()) -> Decision:
    """The detour ``detour`` plans around ``ob`` to a sub-goal past ``s_end`` (m along the
    path), or, when it finds none, a WAIT of ``t_rw`` s (the reason says why)."""
    at = sc.at
    plan, why = detour(sc, ob, s_end, block_cells)
    if plan is None:
        return Decision(Action.WAIT, case, f"{what}: no detour ({why}): wait {t_rw:.1f} s at {at}",
                        wait_s=t_rw, test=test, **common)
    detour_xy, rejoin, sub, dt = plan
    return Decision(Action.DETOUR, case, f"{what}: detour of {len(detour_xy)} waypoints from {at}, rejoining the "
                    f"path at waypoint {rejoin}", detour_xy=detour_xy, rejoin_index=rejoin, subgoal_xy=sub,
                    detour_time_s=dt, test=test, **common)
