"""The error of the timing verification: the analysis refuses, or cannot run."""

from __future__ import annotations

from agentd.errors import AgentError


class TimingError(AgentError):
    """The intention network misses its deadline, or the model checker cannot decide.

    Raised when a configured Planning budget is unsafe (the message names the
    largest safe one), when SPIN or gcc is missing, and when the generated model
    does not behave as a model of this network should (a deadlock, a search depth
    overflow): those last ones are our bug, reported with the checker's output.
    """
