"""Scenario files shipped with posforce (package data, read with importlib.resources)."""
