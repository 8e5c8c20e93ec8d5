"""Planners behind one contract (see :mod:`.base`)."""

from .base import IterationRecord, PlanResult, PlanStatus, Termination

__all__ = ["IterationRecord", "PlanResult", "PlanStatus", "Termination"]
