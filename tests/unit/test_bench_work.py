"""Each process's own work, replayed from a recording through its shell."""

from __future__ import annotations

import math
from pathlib import Path

from zenav.processes.tools.bench.work import SIM_WORK_PARTS, process_work_ms, work_block


def test_process_work_replays_a_recording_through_each_process_shell():
    golden = Path(__file__).resolve().parents[2] / "recordings" / "golden" / "default-3s"
    work = process_work_ms(golden)
    assert work["ticks"] > 150
    for name in ("estimator", "mapper", "planner", "controller"):
        w = work[name]
        assert w["on_tick_ms"] > 0 and w["inputs_ms"] > 0 and w["outputs_ms"] > 0, (name, w)
        assert math.isclose(w["total_ms"], w["inputs_ms"] + w["on_tick_ms"] + w["outputs_ms"])
    sim = work["sim"]  # the sim's own loop on the recorded commands, its recording included
    parts = [f"{p}_ms" for p in SIM_WORK_PARTS]
    assert all(sim[p] > 0 for p in parts), sim
    assert math.isclose(sim["total_ms"], sum(sim[p] for p in parts))

    def block_of(work):
        return work_block({"pipeline": {"record": {"runs": [{"work": work}],
                                                   "cpu_s_per_sim_s_all": {"median": 0.6}}},
                           "sim_alone": {"compute_only": {k: {"median": 100.0} for k in
                                                          ("sense_us", "step_us", "messages_us")}}})

    block = block_of(work)
    assert math.isclose(block["by_process_ms_per_tick"]["sim"], sim["total_ms"])
    assert math.isclose(block["pipeline_cpu_ms_per_tick"], 10.0)
    assert 0 < block["work_share_of_cpu"] < 1
    # a run's work without the sim's own replay: its compute-only figures stand in
    older = block_of({k: v for k, v in work.items() if k != "sim"})
    assert math.isclose(older["by_process_ms_per_tick"]["sim"], 0.3)


def test_the_sims_own_work_replays_the_runs_trajectory(tmp_path):
    """Fed the recorded commands, the replayed sim steps the run's own ground truth: its work is
    the work of that run, not of some other drive."""
    import numpy as np

    from zenav.common.protocol import messages
    from zenav.common.protocol.codec import decode
    from zenav.common.protocol.topics import TOPICS
    from zenav.common.recording.reader import load_run, read_mcap
    from zenav.processes.tools.bench.work import _sim_work

    rec = load_run(Path(__file__).resolve().parents[2] / "recordings" / "golden" / "default-3s")
    topics = rec.topics()
    (tmp_path / "scenario.toml").write_text(rec.scenario_toml())
    _sim_work(tmp_path, topics, max(max(v) for v in topics.values()))
    msgtype = TOPICS["ground_truth/odom"].msgtype
    replayed = [messages.odometry_state(decode(raw, msgtype))
                for channel, _, _, raw in read_mcap(tmp_path / "sim.mcap") if channel.endswith("ground_truth/odom")]
    recorded = [messages.odometry_state(decode(raws[0], msgtype))
                for _, raws in sorted(rec.ticks("sim", "ground_truth/odom").items())]
    assert len(replayed) >= len(recorded) > 150  # to the run's last tick, which the sim may not have sent
    assert np.abs(np.array(replayed[:len(recorded)]) - np.array(recorded)).max() < 1e-9
    assert np.abs(np.array(recorded)[-1, :2] - np.array(recorded)[0, :2]).max() > 0.1  # it drove
