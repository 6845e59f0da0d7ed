"""processes/mapper/timing.py: the per-scan cost measurement of `zenav bench`."""

from zenav.processes.mapper.timing import mapper_update_cost


def test_update_cost_measurement_runs_on_two_map_sizes():
    # no timing is asserted (shared machine); this checks the benchmark hook works and is positive
    assert mapper_update_cost(20.0, beams=45, scans=3) > 0
    assert mapper_update_cost(60.0, beams=45, scans=3) > 0
