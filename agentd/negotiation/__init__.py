"""agentd/negotiation"""
