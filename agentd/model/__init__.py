"""agentd/model"""
