"""agentd/planning"""
