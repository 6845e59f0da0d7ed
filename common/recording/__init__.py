"""Rerun and MCAP sinks, recovery of cut-off files, and the reader of a run folder."""
