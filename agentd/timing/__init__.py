"""Timing verification of the intention network (section 4): one description, SPIN, UPPAAL, monitor."""

from agentd.timing.errors import TimingError
from agentd.timing.exact import WorstPath, is_safe, max_safe_planning_exact, require_safe_exact, worst_path
from agentd.timing.monitor import Histogram, TimingMonitor
from agentd.timing.network import (
    COMPLETED,
    PERCEPTOR,
    STIMULUS,
    Guard,
    Handoff,
    Intention,
    IntentionNetwork,
    default_network,
)
from agentd.timing.search import SearchResult, max_safe_planning, require_safe, search_planning
from agentd.timing.spin import TraceStep, Verdict, check, render_trace
from agentd.timing.uppaal import to_uppaal, write_uppaal

__all__ = [
    "COMPLETED", "PERCEPTOR", "STIMULUS", "Guard", "Handoff", "Histogram", "Intention",
    "IntentionNetwork", "SearchResult", "TimingError", "TimingMonitor", "TraceStep", "Verdict",
    "check", "default_network", "max_safe_planning", "render_trace", "require_safe",
    "search_planning", "to_uppaal", "write_uppaal", "WorstPath", "is_safe", "max_safe_planning_exact",
    "require_safe_exact", "worst_path",
]
