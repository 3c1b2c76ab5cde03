"""agentd: the onboard agent of a UAV fleet doing persistent surveillance."""

__version__ = "0.1.0"
