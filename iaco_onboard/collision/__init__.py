"""The collision layer (Li & Wang 2020, Section 3.2), pure core: numpy + stdlib.

The paper's dynamic-environment strategy for a rover (diameter Dr, speed V_R) among
obstacles (Do, V_DO) moving on routes: predict each obstacle as motion hypotheses (:mod:`.prediction`), intersect
the rover's remaining path R_s with its route DO_s (:mod:`.geometry`), and decide by the
paper's cases (:mod:`.cases`: Case 1 no intersection, Case 2 a crossing and Eqs 2–5, Case 3
a stretch and tests (a)–(c)) — waiting T_RW (Eq 5) or detouring on a local sub-goal path
(:mod:`.detour`).  Beyond the paper: the rover's own drive as the follower drives it
(:mod:`.rover`), a joint passage test over every track's band (:mod:`.joint`), backing out
of a band (:mod:`.retreat`), the policy's one rule over the candidate actions and its WAIT
hold (:mod:`.policy`, :mod:`.decision`), and the executive that gathers the evidence each
scan (:mod:`.executive`).  Units in the names (m, s, rad), map frame,
vehicle clock (time comes in as an argument).  The parameters: :mod:`.params`.
"""

from .decision import Decision, most_restrictive
from .executive import CollisionExecutive, DetourPlanner
from .params import MIN_OBSTACLE_SPEED_M_S, ExecutiveParams
from .policy import BACK_OUT_OF_BAND, DRIVE_OUT_OF_BAND, NO_WAIT_IN_BAND
from .prediction import (Hypothesis, ObstacleMotion, lost_route_hypotheses, measured_motion, motion_from_track,
                         route_segments, run_on_hypothesis, scan_hypotheses, track_hypotheses)

__all__ = ["BACK_OUT_OF_BAND", "DRIVE_OUT_OF_BAND", "CollisionExecutive", "Decision",
           "DetourPlanner", "ExecutiveParams", "Hypothesis", "MIN_OBSTACLE_SPEED_M_S",
           "NO_WAIT_IN_BAND", "ObstacleMotion", "lost_route_hypotheses", "measured_motion",
           "most_restrictive", "motion_from_track", "route_segments", "run_on_hypothesis",
           "scan_hypotheses", "track_hypotheses"]
