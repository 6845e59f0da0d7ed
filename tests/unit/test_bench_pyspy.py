"""The bench's py-spy stacks reduced to the top frames."""

from __future__ import annotations

import pytest
from zenav.processes.tools.bench.pyspy import profile_summary


def test_profile_summary_ranks_self_and_inclusive_frames(tmp_path):
    raw = tmp_path / "p.pyspy.txt"
    raw.write_text('process 1:"python -m zenav.processes.mapper";_loop (common/runtime/loop.py:10);update (m.py:3);walk (m.py:9) 30\n'
                   'process 1:"python -m zenav.processes.mapper";_loop (common/runtime/loop.py:10);publish (n.py:5) 10\n'
                   'process 1:"python -m zenav.processes.mapper";_loop (common/runtime/loop.py:10);Condition.wait (threading.py:3) 50\n')
    p = profile_summary(raw, cpu_ms_per_tick=4.0)
    assert p["samples"] == 40 and p["waiting_samples"] == 50 and p["no_python_frame_samples"] == 0
    assert p["self_pct"][0][:2] == ["walk (m.py)", 75.0]
    assert p["self_pct"][0][2] == pytest.approx(3.0)
    incl = {f: v for f, v, _ in p["inclusive_pct"]}
    assert incl["_loop (common/runtime/loop.py)"] == 100.0 and incl["update (m.py)"] == 75.0
