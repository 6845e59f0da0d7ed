"""`zenav replay --refresh-golden`: the golden recordings (recordings/golden/) re-recorded from
their recipes, with how their summary figures moved, each fresh one replayed once."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from zenav.processes.tools import REPO
from zenav.processes.tools.replay import diff_runs, main, summary_table

GOLDEN_DIR = REPO / "recordings" / "golden"
GOLDEN_RECIPES = GOLDEN_DIR / "recipes.json"
GOLDEN_KEEP = ("*.mcap", "scenario.json", "summary.json")  # what a golden recording needs


def refresh_golden(names: list[str]) -> int:
    """Re-record golden recordings from recipes.json ({name: [zenav run flags]}), keep only what
    replay needs, and print the old and new summary figures side by side."""
    recipes = json.loads(GOLDEN_RECIPES.read_text())
    unknown = sorted(set(names) - set(recipes))
    if unknown:
        print(f"zenav replay --refresh-golden: unknown {unknown[0]!r}; known: {', '.join(recipes)}",
              file=sys.stderr)
        return 2
    env = dict(os.environ, RERUN_ANALYTICS="0")
    for name in names or list(recipes):
        with tempfile.TemporaryDirectory(prefix=f"zenav-golden-{name}-") as tmp:
            fresh = Path(tmp) / name
            cmd = [sys.executable, "-m", "zenav.processes.supervisor", "run", "--out", str(fresh), "--quiet",
                   *recipes[name]]
            print(f"{name}: {' '.join(recipes[name])}")
            done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
            if not (fresh / "summary.json").is_file():
                print(f"{name}: the run failed (exit {done.returncode}):\n{done.stderr[-2000:]}",
                      file=sys.stderr)
                return 1
            new = json.loads((fresh / "summary.json").read_text())
            if new["interrupted"]:
                logs = "".join(f.read_text()[-600:] for f in sorted(fresh.glob("*.log")))
                print(f"{name}: the run ended with {new['outcome']!r}; golden not refreshed\n{logs}",
                      file=sys.stderr)
                return 1
            target = GOLDEN_DIR / name
            old_summary = target / "summary.json"
            old = json.loads(old_summary.read_text()) if old_summary.is_file() else {}
            if target.exists():
                lines, _, _ = diff_runs(target, fresh)
                print("\n".join(summary_table(old, new, "old", "new")))
                print("\n".join(lines))
                shutil.rmtree(target)
            target.mkdir(parents=True)
            for pattern in GOLDEN_KEEP:
                for f in fresh.glob(pattern):
                    shutil.copy2(f, target / f.name)
            size = sum(f.stat().st_size for f in target.iterdir())
            print(f"{name}: refreshed ({size / 1e6:.2f} MB); replaying it once to check")
            if main([str(target), "--out", str(Path(tmp) / "replay")]) != 0:
                print(f"{name}: the fresh recording does not replay to itself: a process is not "
                      "deterministic in lockstep", file=sys.stderr)
                return 1
    return 0
