"""Shared pieces of zenav: topics, codec, bus, tick schedule, scenario, geometry, grid, sinks, metrics."""
