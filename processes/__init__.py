"""zenav's OS processes: sim, estimator, mapper, planner, controller and the supervisor."""
