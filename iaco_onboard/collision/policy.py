"""The policy: the one rule that picks a scan's action from the candidates.

**Candidates**, cheapest first: CONTINUE, WAIT until t, DETOUR via a local sub-goal
(:mod:`.detour`), RETREAT back along the trail (:mod:`.retreat`), STOP.  The cost of a
candidate is its place in that order, the severity of its
:class:`~iaco_onboard.safety.Action` (the safety gate ranks the same actions the same way).

**Evidence** is a rollout of the rover's drive (:mod:`.rover`, as the follower drives)
against the motion hypotheses (:mod:`.prediction`).  Each piece of evidence names the
cheapest candidate that keeps the clearance over its horizon, as a
:class:`.decision.Decision` that carries the numbers it was found with:

* a **verdict** per motion hypothesis, from the paper's cases (:mod:`.cases`; Li & Wang 2020,
  Section 3.2.2).  Case 1 is CONTINUE, Case 2 a WAIT of T_RW (Eqs 2–5), Case 3 a DETOUR (or
  a WAIT), and a STOP when the obstacle is already within the clearance.  A track's
  hypotheses give one verdict, the costliest of them (:func:`.decision.worst_hypothesis`);
  each hypothesis of a lost route gives its own;
* the **joint rollout** (:mod:`.joint`), the rover's passage of every band at once.  Inside
  a band it names the way out (going on, standing, or backing out along the trail).

**The rule**: take the cheapest candidate that all the evidence admits.  A piece of evidence
admits its own candidate and every costlier one.  There are two exceptions, both where a
rollout shows a track running into a rover that stands still:

1. inside a band, when the joint rollout goes on or backs out, a verdict's WAIT is not
   admitted (it assumed a rover outside the band, waiting for it to clear).  It yields to
   the joint rollout; when the rover goes on for it, the decision records so
   (:data:`NO_WAIT_IN_BAND`);
2. a clearance STOP for a track closing in on the rover is not admitted.  The way out
   replaces it: back along the trail when the joint rollout found that
   (:data:`BACK_OUT_OF_BAND`), else on through the band when the joint rollout goes on
   and that track is among its hazards (:data:`DRIVE_OUT_OF_BAND`).  With neither, the
   STOP stands.

Which evidence the decision reads as: among the evidence naming the chosen candidate, the
verdict with the earliest predicted conflict (the paper's quantities).  The joint rollout
is read only when no verdict names that candidate, or when a verdict's WAIT yielded to it
(its numbers then explain the choice).  A candidate chosen by exception 2 records the
rule and the reason of the STOP it replaced (:func:`overrule`); one that goes on past a
WAIT by exception 1 records that WAIT's reason.

**The WAIT hold** (:func:`hold`): a WAIT commits the rover until ``until_s``; only a STOP or a
RETREAT ends it early; at its end the choice is made again.

Pure: no clock, no I/O.  Times s (vehicle clock), distances m, map frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import AbstractSet

from ..safety import Action
from .decision import Decision, most_restrictive

#: The named exceptions by which a cheaper candidate wins: over a verdict's WAIT (exception 1)...
NO_WAIT_IN_BAND = "no_wait_in_band"      # inside a band the joint rollout leaves: go on, no wait
#: ...and over a clearance STOP (exception 2).
BACK_OUT_OF_BAND = "back_out_of_band"    # a track closing in on a rover standing in its band: back out
DRIVE_OUT_OF_BAND = "drive_out_of_band"  # ...or drive on, when the joint rollout goes on through the band


def overrule(winner: Decision, over: Decision, rule: str) -> Decision:
    """``winner`` in place of ``over`` by the named ``rule``; both reasons are kept as they are."""
    return replace(winner, rule=rule, overruled=over.reason)


@dataclass(frozen=True)
class Evidence:
    """One scan's evidence.  ``verdicts``: one per track (its worst hypothesis) and one per
    lost-route hypothesis; ``joint``: the joint rollout's decision (None: no band ahead);
    ``way_back``: the joint rollout's RETREAT along the trail when it found one clear or at
    least better than standing (None: none); ``closing_ids``: the tracks moving toward the
    rover; ``hazard_ids``: the tracks the joint rollout was run against."""

    verdicts: tuple[Decision, ...]
    joint: Decision | None = None
    way_back: Decision | None = None
    closing_ids: AbstractSet[int] = frozenset()
    hazard_ids: AbstractSet[int] = frozenset()

    @property
    def in_band(self) -> bool:
        return self.joint is not None and self.joint.l_rc_m == 0.0


def choose(ev: Evidence) -> Decision | None:
    """The rule (module docstring) over ``ev``; None when there is no verdict (no track).
    The decision's ``others`` lists each distinct other piece of evidence once."""
    if not ev.verdicts:
        return None
    joint = ev.joint
    # exception 1: inside a band that the joint rollout leaves (on or back), no verdict's WAIT
    leaves_band = ev.in_band and joint.action in (Action.CONTINUE, Action.RETREAT)
    admitted = [v for v in ev.verdicts if not (leaves_band and v.action is Action.WAIT)]
    yielded = len(admitted) < len(ev.verdicts)
    evidence = admitted + ([joint] if joint is not None else [])
    cost = max(d.action.severity for d in evidence)
    naming = [v for v in admitted if v.action.severity == cost]
    best = most_restrictive(naming) if naming and not (yielded and joint.action.severity == cost) else joint
    rest = list(ev.verdicts) + ([joint] if joint is not None else [])
    listed = [d for d in rest if d is not best]
    if yielded and best.action is Action.CONTINUE:
        best = overrule(best, most_restrictive([v for v in ev.verdicts if v.action is Action.WAIT]),
                        NO_WAIT_IN_BAND)
    # exception 2: no clearance STOP for a track closing in, when there is a way out
    if best.action is Action.STOP and best.test == "clearance" and best.track_id in ev.closing_ids:
        if ev.way_back is not None:
            best, listed = overrule(ev.way_back, best, BACK_OUT_OF_BAND), rest
        elif (ev.in_band and joint.action is Action.CONTINUE and best.track_id in ev.hazard_ids):
            best, listed = overrule(joint, best, DRIVE_OUT_OF_BAND), rest
    # the rest of the evidence, each distinct one once (a lost route is many alike hypotheses)
    others = tuple(dict.fromkeys((d.track_id, d.action.value, d.case, d.reason) for d in listed))
    return replace(best, others=others)


def hold(held: Decision | None, best: Decision, now_s: float) -> tuple[Decision, Decision | None]:
    """The WAIT hold: (the decision in force at ``now_s``, the WAIT held from now on or None).
    A held WAIT stays in force until its ``until_s`` unless ``best`` is a STOP or a RETREAT;
    a new WAIT is held for its ``wait_s``."""
    if held is not None:
        until = held.until_s if held.until_s is not None else now_s
        if now_s < until and best.action not in (Action.STOP, Action.RETREAT):
            return replace(held, stamp_s=now_s, wait_s=until - now_s), held
    if best.action is Action.WAIT:
        best = replace(best, until_s=now_s + best.wait_s)
        return best, best
    return best, None
