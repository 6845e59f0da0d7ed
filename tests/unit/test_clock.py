"""common/protocol/clock.py: tick <-> ns round trip."""

import numpy as np

from zenav.common.protocol.clock import NS_PER_S, ns_to_stamp, ns_to_tick, stamp_to_ns, tick_to_ns, tick_to_s

N_TICKS = 1_000_000


def test_tick_ns_round_trip_for_every_tick_0_to_a_million():
    ticks = range(N_TICKS + 1)
    ns = [tick_to_ns(k) for k in ticks]
    assert [ns_to_tick(n) for n in ns] == list(ticks)
    ns_arr = np.array(ns, dtype=np.int64)
    assert np.all(np.diff(ns_arr) > 0)
    # floor division: each stamp is less than 1 ns below the exact k/60 s
    lost = np.arange(N_TICKS + 1, dtype=np.int64) * NS_PER_S - ns_arr * 60
    assert np.all((lost >= 0) & (lost < 60))


def test_tick_stamps_are_integers_close_to_sim_seconds():
    rng = np.random.default_rng(0)
    for k in [0, 1, 59, 60, 61, N_TICKS] + rng.integers(0, N_TICKS, 2000).tolist():
        ns = tick_to_ns(k)
        assert isinstance(ns, int) and isinstance(ns_to_tick(ns), int)
        assert abs(ns / NS_PER_S - tick_to_s(k)) < 1e-9


def test_stamp_round_trip_splits_seconds_and_nanoseconds():
    for k in (0, 1, 59, 60, 61, 12345, N_TICKS):
        ns = tick_to_ns(k)
        sec, nanosec = ns_to_stamp(ns)
        assert 0 <= nanosec < NS_PER_S
        assert stamp_to_ns(sec, nanosec) == ns
    assert ns_to_stamp(tick_to_ns(60)) == (1, 0)
