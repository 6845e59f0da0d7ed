"""zenav run --map before anything starts: the map checked, its absolute path handed to every process."""

import argparse
import json

import numpy as np
import pytest

from zenav.common.errors import ConfigError
from zenav.common.grid import GridSpec
from zenav.common.mapfile import digest, load_map, save_map
from zenav.common.runtime.flags import parse_set
from zenav.common.scenario.load import load
from zenav.processes.supervisor.run import prior_map


def test_the_map_is_checked_and_its_absolute_path_goes_to_every_process(tmp_path, monkeypatch):
    sc = load("study")
    grid = GridSpec.covering(sc.world.size_m, sc.mapper.resolution_m)
    save_map(tmp_path / "m.yaml", np.zeros(grid.shape, np.int8), grid)
    monkeypatch.chdir(tmp_path)
    args = argparse.Namespace(map="m.yaml", set=["time_limit_s=3"])
    resolved, prior = prior_map(args, sc)
    path = str(tmp_path / "m.yaml")
    assert resolved.mapper.prior_map == path
    assert prior == {"path": path, "sha256": digest(load_map(tmp_path / "m.yaml"))}
    assert args.set == ["time_limit_s=3", f"mapper.prior_map={json.dumps(path)}"]
    assert parse_set(args.set)["mapper.prior_map"] == path  # what each process's --set reads back


def test_without_a_map_nothing_changes():
    sc = load("study")
    args = argparse.Namespace(map=None, set=[])
    assert prior_map(args, sc) == (sc, None) and args.set == []


def test_a_map_of_another_world_is_refused(tmp_path):
    save_map(tmp_path / "far.yaml", np.zeros((4, 4), np.int8), GridSpec(0.05, (100.0, 100.0), 4, 4))
    with pytest.raises(ConfigError, match="no known cell on the scenario's grid"):
        prior_map(argparse.Namespace(map=tmp_path / "far.yaml", set=[]), load("study"))
