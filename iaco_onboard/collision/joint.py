"""The joint passage test over every track's band (beyond the paper).

Li & Wang's tests (Section 3.2.2) judge one obstacle at a time.  With several tracks, or a
rover already inside a route's band, the executive also judges the rover's passage of the
union of all bands (:func:`.geometry.joint_stretch`, ``[s_in, s_out]`` m along the path)
against every hazard at once (:func:`joint_passage`: the worst margin, m, over the
follower's drive, :mod:`.rover`):

* **Before the bands** (``s_in > 0``): clear (margin > ``passage_margin_m +
  ENTRY_HYSTERESIS_M``, from the speed now and from standstill) → CONTINUE; else a WAIT of
  T_RW (Eq 5) once the rover is within stopping distance of the first band
  (:meth:`ExecutiveParams.stop_distance_m` + one ``SIM_STEP_S`` of travel).  Entering wants
  ``ENTRY_HYSTERESIS_M`` more than going on inside, so a prediction that shifts by a few cm
  once inside does not become a back-out.
* **Inside a band** (``s_in = 0``): going on if that clears it (never stop in a band); a
  rover (nearly, <= 0.3 V_R) standing where standing stays clear of every track for
  ``STAND_HORIZON_S`` WAITs there (test ``"stand"``); else a RETREAT along the trail
  (:mod:`.retreat`) when that is clear; else the least bad of going on, backing out and
  standing, moving having to beat standing by ``LEAST_BAD_MOVE_PENALTY_M``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Sequence

from ..safety import Action
from .decision import Decision
from .geometry import Polyline, joint_stretch
from .hazard import Hazard, standing_margin, worst_margin
from .params import SIM_STEP_S
from .retreat import plan_retreat
from .rover import Drive, passage_samples
from .scene import Scene

#: Entering the bands wants this much (m) more margin than going on inside them.
ENTRY_HYSTERESIS_M = 0.2
#: Inside a band, standing is an option when it stays clear this long (s; 0: never).
STAND_HORIZON_S = 4.0
#: No clear way out: going on or backing out must beat standing by this (m).
LEAST_BAD_MOVE_PENALTY_M = 0.2


def joint_passage(poly: Polyline, hazards: Sequence[Hazard], s_in: float, s_out: float, drive: Drive,
                  step_s: float) -> tuple[float, int | None]:
    """Worst predicted margin (m: distance minus that track's clearance, negative = a
    collision) over the rover's ``drive`` (:func:`.rover.drive_path`) from ``s_in`` to ``s_out``,
    every hazard at once, and the id of the track that sets it.  The rover is sampled from
    now (it is somewhere before the stretch) until its centre leaves ``s_out``."""
    if not hazards:
        return math.inf, None
    ts, arc = passage_samples(drive, s_in, s_out, step_s)
    if len(ts) == 0:
        return math.inf, None
    rov = poly.point_at(arc)
    return worst_margin(rov, ts, hazards)


def joint_decision(sc: Scene, hazards: Sequence[Hazard], trail: Polyline | None,
                   v_meas: float | None) -> tuple[Decision | None, Decision | None]:
    """The joint passage test and the retreat decision (module docstring) over ``hazards``
    (:func:`.hazard.hazards`); ``trail`` the path driven, rover first (None: no retreat),
    ``v_meas`` the measured forward speed (m/s; None: unknown).  Returns (the joint decision
    or None when no band lies ahead, a RETREAT that is clear or at least better than
    standing, or None)."""
    p, rover, poly, grid, v_r, now = sc.params, sc.rover, sc.poly, sc.grid, sc.v_r, sc.now_s
    stretch = joint_stretch(poly, hazards) if hazards else None
    if stretch is None:
        return None, None
    s_in, s_out = stretch
    a = p.start_accel_m_s2
    if v_meas is None or not math.isfinite(v_meas):
        lag_now, v_now = 0.0, v_r
    else:
        v_now = min(max(float(v_meas), 0.0), v_r)
        lag_now = (v_r - v_now) ** 2 / (2.0 * a * v_r)
    at = sc.at
    by_id = {h.track_id: h for h in hazards}
    ids = ", ".join(str(i) for i in dict.fromkeys(h.track_id for h in hazards))   # each track once
    c_cell = grid.xy_to_cell(*poly.point_at(s_in)[0])
    common = dict(stamp_s=now, conflict_cells=(grid.cell_number(c_cell),) if grid.in_bounds(c_cell) else (),
                  l_rc_m=s_in, t_rc_s=s_in / v_r)
    if s_in > 0.0:
        # from the speed now, and from standstill (a wait may come first)
        drives = (sc.drive(v_now), sc.drive(0.0))
        res = [joint_passage(poly, hazards, s_in, s_out, dr, SIM_STEP_S) for dr in drives]
        worst, who = min(res, key=lambda r: r[0])
        # entering wants ENTRY_HYSTERESIS_M more margin than going on inside does: a
        # prediction that shifts by a few cm once in the band must not turn into a back-out
        if worst > p.passage_margin_m + ENTRY_HYSTERESIS_M:
            return Decision(Action.CONTINUE, 2, f"joint passage test over tracks {ids}: the {s_out - s_in:.2f} m "
                            f"through their bands is clear (margin {worst:.2f} m): continue", track_id=who,
                            test="joint", c_doc_m=worst, **common), None
        d_act = p.stop_distance_m(v_now) + v_r * SIM_STEP_S
        what = (f"joint passage test over tracks {ids}: track {who} comes within {worst + by_id[who].clearance_m:.2f} m "
                f"of the rover on the {s_out - s_in:.2f} m through the bands")
        if s_in > d_act:
            return Decision(Action.CONTINUE, 2, f"{what}: continue, re-checked every scan ({s_in:.2f} m to the "
                            "first band)", track_id=who, test="joint", c_doc_m=worst, **common), None
        t_rw = by_id[who].t_rw_s
        return Decision(Action.WAIT, 2, f"{what}: wait {t_rw:.1f} s at {at}, {s_in:.2f} m before the first band",
                        track_id=who, test="joint", c_doc_m=worst, wait_s=t_rw, **common), None
    # inside a band: on if that clears it, else back out, never stand in it
    # (an unknown speed: the worse of cruising and setting off from standstill)
    drives = ((sc.drive(v_now), sc.drive(0.0)) if v_meas is None
              else (sc.drive(v_now),))
    fwd, fwho = min((joint_passage(poly, hazards, 0.0, s_out, dr, SIM_STEP_S) for dr in drives),
                    key=lambda r: r[0])
    nearly_standing = v_now <= 0.3 * v_r
    going_on = Decision(Action.CONTINUE, 2, f"inside the bands of tracks {ids}: going on clears them in "
                        f"{s_out:.2f} m (margin {fwd:.2f} m): continue (never stop in a band)", track_id=fwho,
                        test="joint", c_doc_m=fwd, **common)
    # a rover (nearly) standing in a band sets off into it as if entering it (it stopped at
    # the band's edge, a few cm in): with ENTRY_HYSTERESIS_M more, unless standing is no
    # better (a margin of a few tenths is within a route end's error)
    if fwd > p.passage_margin_m + (ENTRY_HYSTERESIS_M if nearly_standing else 0.0):
        return going_on, None
    lag_back = p.reaction_time_s + v_now / p.stop_decel_m_s2     # braking; the drive back sets off from 0
    horizon = max(3.0, lag_now + s_out / v_r)
    stay, swho = standing_margin(rover, hazards, horizon, SIM_STEP_S)
    if STAND_HORIZON_S > 0 and nearly_standing:
        # (nearly) standing where no track comes within its clearance for a while (e.g. just
        # inside a band's edge): wait there, re-checked every scan, rather than back out and
        # come forward again (the back-out / wait cycle at the band edge)
        calm, cwho = standing_margin(rover, hazards, max(horizon, STAND_HORIZON_S), SIM_STEP_S)
        if calm > p.passage_margin_m:
            cwho = cwho if cwho in by_id else fwho
            t_rw = by_id[cwho].t_rw_s if cwho in by_id else p.rover_diameter_m / v_r
            return Decision(Action.WAIT, 2, f"inside the bands of tracks {ids}: track {fwho} would meet the rover "
                            f"going on (margin {fwd:.2f} m) but standing stays clear for "
                            f"{max(horizon, STAND_HORIZON_S):.1f} s (margin {calm:.2f} m): wait {t_rw:.1f} s "
                            f"at {at}", track_id=cwho, test="stand", c_doc_m=calm, wait_s=t_rw, **common), None
    if fwd > p.passage_margin_m:
        return going_on, None
    ret = plan_retreat(trail, hazards, p, lag_back)
    retreat = retreat_better = None
    if ret is not None:
        wps, rmargin, rwho = ret
        back = float(sum(math.dist(wps[i], wps[i + 1]) for i in range(len(wps) - 1)))
        rwho = rwho if rwho is not None else fwho
        t_rw = by_id[rwho].t_rw_s if rwho in by_id else p.rover_diameter_m / v_r
        retreat = Decision(Action.RETREAT, 2, f"inside the bands of tracks {ids}: track {fwho} would meet the rover "
                           f"going on (margin {fwd:.2f} m): back out {back:.2f} m along the trail from {at} "
                           f"(margin {rmargin:.2f} m)", track_id=rwho, test="retreat", c_doc_m=rmargin,
                           retreat_xy=wps, wait_s=t_rw, **common)
        if rmargin > p.passage_margin_m:
            return retreat, retreat
        if rmargin > stay + 0.1:
            retreat_better = retreat
    # no clear way out: the least bad of going on, backing out and standing
    # (moving must beat standing by LEAST_BAD_MOVE_PENALTY_M: a near tie is no reason to drive into it)
    k = LEAST_BAD_MOVE_PENALTY_M
    options = [(fwd - k, "forward"), (stay, "stay")] + ([(ret[1] - k, "retreat")] if ret is not None else [])
    m, how = max(options)
    if how == "retreat":
        retreat = replace(retreat, reason=retreat.reason + ", the least bad way out")
        return retreat, retreat
    if how == "forward":
        return Decision(Action.CONTINUE, 2, f"inside the bands of tracks {ids}: no clear way out, going on is the "
                        f"least bad (margin {fwd:.2f} m, standing {stay:.2f} m"
                        f"{'' if ret is None else f', backing out {ret[1]:.2f} m'}): continue", track_id=fwho,
                        test="joint", c_doc_m=fwd, **common), retreat_better
    t_rw = by_id[swho].t_rw_s if swho in by_id else p.rover_diameter_m / v_r
    return Decision(Action.WAIT, 2, f"inside the bands of tracks {ids}: no clear way out, standing is the least "
                    f"bad (margin {stay:.2f} m, going on {fwd:.2f} m"
                    f"{'' if ret is None else f', backing out {ret[1]:.2f} m'}): wait {t_rw:.1f} s at {at}",
                    track_id=swho, test="joint", c_doc_m=stay, wait_s=t_rw, **common), retreat_better
