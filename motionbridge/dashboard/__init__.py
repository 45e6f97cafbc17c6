"""The operator dashboard (Viser): 3D platform, read-outs, charts, controls, transport-delay panel.

:class:`Dashboard` serves the page from snapshots and posts operator commands; :class:`DemoFeed` is a
synthetic stand-in for the runtime (tests, looking at the page). See ``docs/dashboard.md``.
"""

from motionbridge.dashboard.app import Dashboard, DashboardStats
from motionbridge.dashboard.demo import DemoFeed, DemoParams, FeedStats

__all__ = ["Dashboard", "DashboardStats", "DemoFeed", "DemoParams", "FeedStats"]
