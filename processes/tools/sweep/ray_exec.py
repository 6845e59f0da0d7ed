"""Running a sweep's runs on a Ray cluster (`--ray auto|ADDRESS`, the optional extra `zenav[ray]`).

Each run is one Ray task reserving JOB_CORES CPUs. The task makes the run in a temporary folder on
its node with the same `zenav run` as the local executor and returns the folder packed as a tar
(only summary.json and scenario.json with --summaries-only), which the driver unpacks into
--out/runs/<run id>. A run whose worker died, or whose supervisor was killed by a signal (no
complete summary), is retried by Ray up to max_retries times; an Attempts actor counts the tries,
and sweep.json records them. A run that ended on its own (goal or not) is never retried.
Every node needs zenav installed, and a scenario given as a file at the same path.
"""

from __future__ import annotations

import io
import shutil
import socket
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from zenav.processes.tools.sweep.axes import SweepError
from zenav.processes.tools.sweep.local import JOB_CORES, execute
from zenav.processes.tools.sweep.plan import Run

SUMMARY_FILES = ("summary.json", "scenario.json")
CONNECT_TIMEOUT_S = 3.0


class RunDied(RuntimeError):
    """The run's supervisor died without a complete summary: Ray retries the task."""


def pack(run_dir: Path, summaries_only: bool) -> bytes:
    """run_dir as a gzipped tar of its contents (only SUMMARY_FILES when summaries_only)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz", compresslevel=1) as tar:
        for path in sorted(run_dir.rglob("*")):
            rel = path.relative_to(run_dir)
            if path.is_file() and (not summaries_only or str(rel) in SUMMARY_FILES):
                tar.add(path, arcname=str(rel))
    return buf.getvalue()


def unpack(data: bytes, run_dir: Path) -> None:
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    with tarfile.open(fileobj=io.BytesIO(data), mode="r:gz") as tar:
        tar.extractall(run_dir, filter="data")


def run_task(run: Run, sets: tuple[str, ...], namespace: str, timeout_s: float, summaries_only: bool,
             attempts) -> tuple[dict, bytes]:
    """The body of one Ray task: (result, packed run folder)."""
    import ray

    attempt = ray.get(attempts.next.remote(run.run_id))
    tmp = Path(tempfile.mkdtemp(prefix=f"zenav-sweep-{run.index}-"))
    try:
        result = execute(run, tmp / run.run_id, sets, namespace, timeout_s)
        if not result["complete"] and result["rc"] != 2:  # 2: bad input, the same on every try
            raise RunDied(f"{run.run_id}: supervisor exit {result['rc']} without a complete summary "
                          f"(attempt {attempt})")
        return dict(result, node=socket.gethostname()), pack(tmp / run.run_id, summaries_only)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def check_address(address: str) -> None:
    """An explicit HOST:PORT (or ray://HOST:PORT) must accept a TCP connection: a dead address is a
    one-line error at once, not Ray's minute of retries."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise SweepError(f"--ray {address!r}: expected auto or HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        raise SweepError(f"--ray {address}: unreachable ({exc.strerror or exc}); start a cluster "
                         f"with `ray start --head` or pass --ray auto") from None


class RayExecutor:
    def __init__(self, address: str, summaries_only: bool = False, max_retries: int = 2):
        check_address(address)
        try:
            import ray
        except ImportError:
            raise SweepError("--ray needs Ray: pip install 'zenav[ray]'") from None
        self.ray, self.address = ray, address
        self.summaries_only, self.max_retries = summaries_only, max_retries
        self.owned = not ray.is_initialized()
        if self.owned:
            try:
                ray.init(address=address, log_to_driver=False, configure_logging=False)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise SweepError(f"--ray {address}: {str(exc).splitlines()[0]}") from None
        self.jobs = int(ray.cluster_resources().get("CPU", 0)) // JOB_CORES

    def describe(self) -> dict:
        return {"kind": "ray", "address": self.address, "cpus_per_run": JOB_CORES,
                "cluster_cpus": self.ray.cluster_resources().get("CPU"), "jobs": self.jobs,
                "max_retries": self.max_retries, "summaries_only": self.summaries_only}

    def run_all(self, runs: list[Run], out: Path, sets: tuple[str, ...], tag: str, timeout_s: float,
                on_done: Callable[[Run, dict], None]) -> None:
        ray = self.ray
        attempts = ray.remote(num_cpus=0)(Attempts).remote()
        task = ray.remote(run_task).options(num_cpus=JOB_CORES, max_retries=self.max_retries,
                                             retry_exceptions=[RunDied])
        pending = {task.remote(r, sets, r.namespace(tag), timeout_s, self.summaries_only, attempts): r
                   for r in runs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            run = pending.pop(done[0])
            t0 = time.monotonic()
            try:
                result, data = ray.get(done[0])
                unpack(data, out / run.run_id)
            except (ray.exceptions.RayError, RunDied) as exc:
                result = {"rc": None, "complete": False, "error": str(exc).splitlines()[0][:300]}
            tries = ray.get(attempts.count.remote(run.run_id))
            on_done(run, dict(result, attempts=tries, retried=tries > 1,
                              fetch_s=round(time.monotonic() - t0, 2)))
        if self.owned:
            ray.shutdown()

    def stop(self) -> None:
        if self.ray.is_initialized() and self.owned:
            self.ray.shutdown()


class Attempts:
    """A Ray actor: how many times each run's task has started (a retry starts it again)."""

    def __init__(self):
        self.counts: dict[str, int] = {}

    def next(self, run_id: str) -> int:
        self.counts[run_id] = self.counts.get(run_id, 0) + 1
        return self.counts[run_id]

    def count(self, run_id: str) -> int:
        return self.counts.get(run_id, 0)
