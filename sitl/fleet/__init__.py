"""A fleet of real processes: N ``sitl`` vehicles and N ``agentd`` daemons, on localhost or in network namespaces.

``launcher`` starts and stops the fleet (``Fleet``) and asks it its status;
``demo`` is ``make demo``; ``fieldrun`` reads what a fleet did from its own
records; ``netns`` puts every vehicle in its own network namespace with delay,
loss and cuts between them, the delay applied by ``delayer``.
"""

from sitl.fleet.launcher import Fleet, free_port_base, free_udp_ports, listen_states, query_status

__all__ = ["Fleet", "free_port_base", "free_udp_ports", "listen_states", "query_status"]
