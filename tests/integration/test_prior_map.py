"""Prior maps end to end: `zenav map save` of a run's final map, and `zenav run --map` driving another
seed's run against it with mapping off (the map it publishes is the prior, unchanged)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from zenav.common.evaluation.series import maps
from zenav.common.grid import OCCUPIED
from zenav.common.mapfile import digest, load_map, static_layer
from zenav.processes.cli import last_map

REPO = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, RERUN_ANALYTICS="0")


def zenav(*argv: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
    """`zenav ARGV` on this interpreter."""
    main = "import sys; from zenav.processes.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", main, *argv], cwd=REPO, env=ENV, capture_output=True,
                          text=True, timeout=timeout_s)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """The `study` scenario mapped on seed 1, its map saved, and seed 2 driven against that map."""
    root = tmp_path_factory.mktemp("prior")
    first = zenav("run", "--scenario", "study", "--seed", "1", "--out", str(root / "s1"), "--quiet")
    assert first.returncode == 0, first.stdout + first.stderr
    save = zenav("map", "save", str(root / "s1"), str(root / "maps" / "study.yaml"))
    assert save.returncode == 0, save.stderr
    second = zenav("run", "--scenario", "study", "--seed", "2", "--map", str(root / "maps" / "study.yaml"),
                   "--out", str(root / "s2"), "--quiet")
    return root, second


def test_map_save_writes_the_runs_last_map_as_map_server_yaml_and_pgm(saved):
    root, _ = saved
    meta = yaml.safe_load((root / "maps" / "study.yaml").read_text())
    assert meta == {"image": "study.pgm", "mode": "trinary", "resolution": 0.05, "origin": [-0.5, -0.5, 0.0],
                    "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    _, grid, occ = last_map(root / "s1", "carter")
    data = (root / "maps" / "study.pgm").read_bytes()
    header = f"P5\n{grid.width} {grid.height}\n255\n".encode()
    assert data.startswith(header) and len(data) == len(header) + grid.width * grid.height
    assert set(np.unique(np.frombuffer(data[len(header):], np.uint8))) <= {0, 205, 254}
    m = load_map(root / "maps" / "study.yaml")
    assert np.array_equal(m.occ, occ) and (occ == OCCUPIED).sum() > 100  # walls were mapped
    assert m.grid.origin_xy == grid.origin_xy and (m.grid.width, m.grid.height) == (grid.width, grid.height)


def test_a_run_with_a_prior_map_reaches_its_goal_and_publishes_the_prior_as_its_map(saved):
    root, second = saved
    assert second.returncode == 0, second.stdout + second.stderr
    summary = json.loads((root / "s2" / "summary.json").read_text())
    yaml_path = root / "maps" / "study.yaml"
    assert summary["prior_map"] == {"path": str(yaml_path), "sha256": digest(load_map(yaml_path))}
    assert "prior map:" in second.stdout
    published = list(maps(root / "s2", "carter"))
    assert len(published) > 20
    prior = static_layer(yaml_path, published[0][1])
    assert all(np.array_equal(occ, prior) for _, _, occ in published)
    assert summary["localization"]["rms_pos_err_m"] < 0.02


def test_a_missing_or_malformed_map_exits_2_with_one_line(tmp_path):
    missing = zenav("run", "--scenario", "study", "--map", str(tmp_path / "none.yaml"), "--out",
                    str(tmp_path / "r1"), timeout_s=60)
    assert missing.returncode == 2 and missing.stderr.strip().count("\n") == 0
    assert "none.yaml: cannot read the map" in missing.stderr
    (tmp_path / "bad.yaml").write_text("image: bad.pgm\nresolution: 0.05\norigin: [0, 0]\n"
                                       "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    malformed = zenav("run", "--scenario", "study", "--map", str(tmp_path / "bad.yaml"), "--out",
                      str(tmp_path / "r2"), timeout_s=60)
    assert malformed.returncode == 2 and malformed.stderr.strip().count("\n") == 0
    assert "origin: expected [x, y, yaw]" in malformed.stderr
    not_a_run = zenav("map", "save", str(tmp_path), str(tmp_path / "m.yaml"), timeout_s=60)
    assert not_a_run.returncode == 2 and "no map in mapper.mcap" in not_a_run.stderr
