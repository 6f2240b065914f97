"""Scenario files (data): scripted sessions for `mentalist script`."""
