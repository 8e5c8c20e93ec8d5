"""Executive decisions and how they are weighed against each other.

A :class:`Decision` is one scan's verdict: CONTINUE, WAIT, DETOUR, RETREAT or STOP, with the
paper's quantities (L_RC, T_RC, L_DOC, C_DOC, T_RW; Li & Wang 2020, Eqs 2–5) where a
per-track test made it.  All times s (vehicle clock), distances m, map frame.  With several
tracks (or motion hypotheses) the most restrictive wins (:func:`most_restrictive`: STOP >
RETREAT > DETOUR > WAIT > CONTINUE, ties to the earliest predicted conflict).  How the
scan's decisions are weighed into one is the policy's rule (:mod:`.policy`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

from ..safety import Action, ActionRequest, arbitrate
from .geometry import XY

#: A STOP keeps the rover standing this long (vehicle s) unless the next scan's decision renews it.
STOP_HOLD_S = 1.0


@dataclass(frozen=True)
class Decision:
    """One executive decision (all times s, distances m, map frame, vehicle clock).

    ``conflict_cells`` are paper cell numbers: (C,) for Case 2, (C1, C2) for Case 3;
    ``intersection_cells`` every shared cell of the deciding intersection.  ``detour_xy``
    are waypoints from the rover's cell to the sub-goal; the runtime follows
    ``detour_xy + path[rejoin_index:]``."""

    action: Action
    case: int
    reason: str
    stamp_s: float
    track_id: int | None = None
    conflict_cells: tuple[int, ...] = ()
    intersection_cells: tuple[int, ...] = ()
    intersection_xy: tuple[XY, ...] = ()
    l_rc_m: float | None = None
    t_rc_s: float | None = None              # rover's time to the conflict (C or the meeting)
    t_obstacle_s: float | None = None        # obstacle's time to C / C2
    l_doc_m: float | None = None
    c_doc_m: float | None = None
    wait_s: float = 0.0
    until_s: float | None = None
    detour_xy: tuple[XY, ...] = ()
    rejoin_index: int | None = None
    subgoal_xy: XY | None = None
    detour_time_s: float | None = None
    retreat_xy: tuple[XY, ...] = ()          # RETREAT: the trail to back along, rover first
    test: str = ""                           # "instant", "window", "(a)", "(b)", "(c)", "same-direction", ...
    others: tuple[tuple, ...] = field(default=(), compare=False)  # (track_id, action, case, reason) of the rest
    rule: str = ""                           # the policy's named exception by which this action won
    overruled: str = ""                      # ...and the reason of the decision it overruled

    @property
    def text(self) -> str:
        """The decision as a person reads it: its reason, and the rule that let it win."""
        if not self.rule:
            return self.reason
        return f"{self.reason} [{self.rule}, over: {self.overruled}]"

    def holds_rover(self, now_s: float) -> bool:
        """Whether this decision keeps the rover standing at ``now_s`` (vehicle s): a WAIT
        until ``until_s`` (None: until the next decision), a STOP for ``STOP_HOLD_S`` after
        it was made (the executive makes it again on every scan while it applies)."""
        if self.action is Action.WAIT:
            return self.until_s is None or now_s < self.until_s
        return self.action is Action.STOP and now_s - self.stamp_s <= STOP_HOLD_S

    def refused(self, why: str) -> "Decision":
        """This decision refused by the runtime for ``why`` (a detour it will not follow): a
        STOP in its place, its reason saying both."""
        return replace(self, action=Action.STOP, detour_xy=(), rejoin_index=None, reason=f"{self.reason}; {why}: stop")

    @property
    def conflict_time_s(self) -> float:
        return self.t_rc_s if self.t_rc_s is not None else math.inf

    def as_dict(self) -> dict:
        def r(v):
            if v is None:
                return None
            return round(float(v), 4) if math.isfinite(v) else None
        return {
            "stamp_s": r(self.stamp_s), "action": self.action.value, "case": self.case,
            "track_id": self.track_id, "reason": self.reason, "test": self.test,
            "conflict_cells": list(self.conflict_cells), "intersection_cells": list(self.intersection_cells),
            "intersection_xy": [[r(v) for v in p] for p in self.intersection_xy],
            "l_rc_m": r(self.l_rc_m), "t_rc_s": r(self.t_rc_s), "t_obstacle_s": r(self.t_obstacle_s),
            "l_doc_m": r(self.l_doc_m), "c_doc_m": r(self.c_doc_m), "wait_s": r(self.wait_s),
            "until_s": r(self.until_s), "detour_xy": [[r(v) for v in p] for p in self.detour_xy],
            "rejoin_index": self.rejoin_index,
            "subgoal_xy": None if self.subgoal_xy is None else [r(v) for v in self.subgoal_xy],
            "detour_time_s": r(self.detour_time_s),
            "retreat_xy": [[r(v) for v in p] for p in self.retreat_xy],
            "others": [{"track_id": o[0], "action": o[1], "case": o[2], "reason": o[3]} for o in self.others],
            "rule": self.rule, "overruled": self.overruled,
        }


def worst_hypothesis(decisions: Sequence[Decision]) -> Decision:
    """One track's decision over its motion hypotheses: the most restrictive, and among
    equals the one predicting it closest (a CONTINUE that foresees a conflict over one
    that sees none)."""
    return min(decisions, key=lambda d: (-d.action.severity, d.conflict_time_s,
                                         d.c_doc_m if d.c_doc_m is not None else math.inf))


def most_restrictive(decisions: Sequence[Decision]) -> Decision:
    """STOP > RETREAT > DETOUR > WAIT > CONTINUE; ties to the earliest predicted conflict,
    then to the first given: :func:`iaco_onboard.safety.arbitrate` over the decisions."""
    if not decisions:
        raise ValueError("no decisions")
    return arbitrate(ActionRequest(d.action, "executive", d.reason, d.conflict_time_s, payload=d)
                     for d in decisions).payload
