"""Figures from a run: arrays in, figures out; the summary reads the run once, then scores."""
