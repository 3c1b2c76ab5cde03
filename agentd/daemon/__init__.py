"""The onboard daemon: beliefs, intentions, scheduler, and the adapters they drive."""
