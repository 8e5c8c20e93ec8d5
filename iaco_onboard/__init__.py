"""iaco-onboard: the onboard planner process and its pure planning core."""

__version__ = "0.1.0"
