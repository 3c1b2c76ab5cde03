"""The four intentions of section 3.4, one module each."""

from agentd.daemon.intentions.broker import Broker
from agentd.daemon.intentions.planning import Planning
from agentd.daemon.intentions.reactive import Reactive
from agentd.daemon.intentions.safe_path import SafePath

__all__ = ["Broker", "Planning", "Reactive", "SafePath"]
