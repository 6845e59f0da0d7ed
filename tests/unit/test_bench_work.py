"""Each process's own work, replayed from a recording through its shell."""

from __future__ import annotations

import math
from pathlib import Path

from zenav.processes.tools.bench.work import process_work_ms, work_block


def test_process_work_replays_a_recording_through_each_process_shell():
    golden = Path(__file__).resolve().parents[2] / "recordings" / "golden" / "default-3s"
    work = process_work_ms(golden)
    assert work["ticks"] > 150
    for name in ("estimator", "mapper", "planner", "controller"):
        w = work[name]
        assert w["on_tick_ms"] > 0 and w["inputs_ms"] > 0 and w["outputs_ms"] > 0, (name, w)
        assert math.isclose(w["total_ms"], w["inputs_ms"] + w["on_tick_ms"] + w["outputs_ms"])
    block = work_block({"pipeline": {"record": {"runs": [{"work": work}],
                                                "cpu_s_per_sim_s_all": {"median": 0.6}}},
                        "sim_alone": {"compute_only": {k: {"median": 100.0} for k in
                                                       ("sense_us", "step_us", "messages_us")}}})
    assert math.isclose(block["by_process_ms_per_tick"]["sim"], 0.3)
    assert math.isclose(block["pipeline_cpu_ms_per_tick"], 10.0)
    assert 0 < block["work_share_of_cpu"] < 1
