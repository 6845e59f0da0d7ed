"""A run's recordings: the Rerun and MCAP sinks, the one reader of a run folder, the comparison of
two recordings, the recovery of cut-off files, and the library versions a run notes."""
