"""Live bench dashboard: follow a folder of records while they are acquired (``flpee dashboard``).

Modules: :mod:`.reader` (incremental, read-only CSV follower), :mod:`.anomalies` (the rules and their
monitor), :mod:`.view` (non-destructive transforms, study export, indicators, model cycle), :mod:`.app`
(the Bokeh server application), :mod:`.replay` (stream an existing record at its pace), :mod:`.command`
(the CLI command).  See ``docs/dashboard.md``.
"""

from .anomalies import RULES, AnomalyMonitor, ChannelLimits, Flag, RuleOptions, channel_limits, noise_residuals
from .command import dashboard_command
from .reader import LiveRecord, find_runs

__all__ = ["RULES", "AnomalyMonitor", "ChannelLimits", "Flag", "LiveRecord", "RuleOptions", "channel_limits",
           "dashboard_command", "find_runs", "noise_residuals"]
