"""agentd/timing"""
