"""zenoh's receiving runtimes handed over to its application one, and inline callbacks on that
thread: what each process's Bus.open sets up (ZENOH_RUNTIME is read once per process, so each
case runs in a fresh one)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

OPEN_AND_REPORT = textwrap.dedent("""
    import os, threading, time
    from pathlib import Path
    from zenav.common.errors import ZenavError
    from zenav.common.protocol import messages
    from zenav.common.protocol.codec import encode
    from zenav.common.protocol.topics import TOPICS
    from zenav.common.runtime.bus import Bus
    from zenav.common.runtime.spawn import free_port
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    try:
        bus = Bus.open(listen=[endpoint])
    except ZenavError as exc:
        print("error:", exc)
        raise SystemExit(2)
    peer = Bus.open(connect=[endpoint])  # a second session: its samples come over the loopback link
    heard = {}
    def on(name):
        def cb(raw):
            comm = Path(f"/proc/self/task/{threading.get_native_id()}/comm").read_text().strip()
            heard.setdefault(name, comm)
        return cb
    bus.subscribe("clock", on("inline"), inline=True)
    bus.subscribe("cmd_vel", on("indirect"))
    time.sleep(0.5)
    peer.publisher("clock").put(encode(messages.clock(1), TOPICS["clock"].msgtype))
    peer.publisher("cmd_vel").put(encode(messages.twist_stamped(1, 0.1, 0.0), TOPICS["cmd_vel"].msgtype))
    deadline = time.monotonic() + 5
    while len(heard) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    names = sorted({Path(t, "comm").read_text().strip().rstrip("0123456789")
                    for t in Path("/proc/self/task").iterdir()})
    print("runtime after open:", os.environ.get("ZENOH_RUNTIME"))
    print("threads:", " ".join(names))
    print("inline:", heard.get("inline"))
    print("indirect:", heard.get("indirect"))
    peer.close()
    bus.close()
""")


def _run(runtime: str | None):
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if runtime is not None:
        env["ZENOH_RUNTIME"] = runtime
    p = subprocess.run([sys.executable, "-c", OPEN_AND_REPORT], env=env, capture_output=True, text=True, timeout=60, check=False)
    return p.returncode, dict(line.split(": ", 1) for line in p.stdout.splitlines() if ": " in line)


def test_one_runtime_thread_runs_the_network_and_the_inline_callbacks():
    rc, out = _run(None)
    assert rc == 0, out
    threads = out["threads"].split()
    assert "app-" in threads and not {"rx-", "tx-", "acc-", "net-"} & set(threads)  # handed over to app
    assert out["inline"].startswith("app-")  # no hand-over to a Python thread
    assert not out["indirect"].startswith("app-")
    # set for the first open only: what this process starts chooses its own
    assert out["runtime after open"] == "None"


def test_an_empty_value_gets_the_default_and_a_users_own_is_kept():
    rc, out = _run("")
    assert rc == 0 and not {"rx-", "acc-"} & set(out["threads"].split())
    own = "(rx: (worker_threads: 1))"
    rc, out = _run(own)
    assert rc == 0 and out["runtime after open"] == own and {"rx-", "acc-"} <= set(out["threads"].split())


def test_a_malformed_value_is_a_config_error_not_a_crash():
    rc, out = _run("(bogus")
    assert rc == 2 and out["error"].startswith("ZENOH_RUNTIME='(bogus': zenoh cannot start its runtimes")


def test_opens_at_once_leave_the_environment_as_it_was():
    """Bus.open on several threads at once: none takes another's setting for the user's own and
    leaves it behind for what the process starts next (a router would inherit it)."""
    code = textwrap.dedent("""
        import os, threading
        from zenav.common.runtime.bus import Bus
        buses = []
        threads = [threading.Thread(target=lambda: buses.append(Bus.open())) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        print("runtime after open:", os.environ.get("ZENOH_RUNTIME"))
        for b in buses:
            b.close()
    """)
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60, check=False)
    assert p.returncode == 0 and "runtime after open: None" in p.stdout, p.stdout + p.stderr
