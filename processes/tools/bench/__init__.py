"""bench (`zenav bench`): how fast the pipeline runs on this machine, and where its time goes.

    zenav bench [--out FILE] [--quick] [--repeats N] [--pipeline-repeats N] [--realtime-soak S]
                [--time-limit-s S] [--profile [--py-spy PATH] [--profile-s S]]

Measures, each on this machine, and prints a table and writes JSON (default bench.json):
- pipeline: `zenav run` on `default` in lockstep, recording and with --no-record. Two real-time
  factors: `summary_rtf` (summary.json: sim time over the supervisor's whole wall time, start-up and
  the summary included) and `steady_rtf` (a bench-side observer on the run's bus: ticks between the
  first and the last `clock` it hears, over the wall time between them);
- tick latency: the observer's monotonic time from hearing `clock` k to hearing `cmd_vel` k (both
  one loopback hop from their publishers, so the hop cancels to first order);
- per process: CPU seconds per sim second (from /proc/<pid>/stat, sampled every 0.2 s, between the
  first and last clock) and peak memory (VmHWM);
- the sim alone: SimCore.sense + step + encode + put on a real zenoh session, lockstep with a
  second process that answers each clock with a cmd_vel (the ceiling), and without the bus;
- zenoh hop latency between two processes on loopback, raw bytes (64 B, 1500 B) and through the
  codec (a TwistStamped and a LaserScan, encode + put + deliver + decode), one-way on the shared
  CLOCK_MONOTONIC;
- per-operation costs of the pure cores, in CPU time of the calling thread (robust to a loaded
  machine): EKF step, controller step, mapper update vs map size and beam count, occupancy +
  costmap, inflation, OMPL solve on `default`; the mapper's growth with map size and beam count
  (cores.mapper_update_cost, map_publish_cost) in wall time.
- each process's own work (`work`): the first recorded pipeline run's inputs fed to each downstream
  process's shell through its real inbox callbacks, and the sim's own loop on the run's recorded
  commands, one process at a time, no bus (process_work_ms), against the CPU the pipeline spent
  per sim tick: what the robotics and its recording cost, and what the rest is.
Cheap figures are repeated (--repeats), pipeline runs too (--pipeline-repeats, default 3), and
reported as min/median/max over repeats. With --profile,
one more recorded pipeline run is sampled by py-spy per process during the ticking phase; the
top self/inclusive costs per process go into the JSON (`profile`) and the raw collapsed stacks
(flamegraph.pl input) into <out>.pyspy/.

Modules: cli (flags, the order of the measurements), cores (the pure cores' costs), hops (two
processes on loopback: hop latency, the sim-alone ceiling), pipeline (`zenav run` observed, the
realtime soak), procfs (CPU and memory from /proc), pyspy (profiles), work (each process's own
work on a recording), report (targets and the table), stats.
"""

from zenav.processes.tools.bench.cli import main

__all__ = ["main"]
