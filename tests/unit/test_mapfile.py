"""common/mapfile.py: maps in the ROS map_server format (YAML + PGM), written as Nav2's map_saver
writes them and read by map_server's trinary rule."""

import math

import numpy as np
import pytest
import yaml

from zenav.common.errors import ConfigError
from zenav.common.grid import GridSpec
from zenav.common.mapfile import digest, load_map, read_pgm, resample, save_map, static_layer

GRID = GridSpec(0.05, (-0.5, -0.25), 7, 5)


def sample_map(seed: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).choice(np.array([-1, 0, 100], np.int8), size=GRID.shape)


def write_map(folder, pixels: np.ndarray, **meta) -> object:
    """A map_server YAML of `meta` over a P5 PGM of `pixels` (top row first), as a user would hand one."""
    h, w = pixels.shape
    (folder / "m.pgm").write_bytes(f"P5\n# a comment\n{w} {h}\n255\n".encode() + pixels.astype(np.uint8).tobytes())
    fields = {"image": "m.pgm", "resolution": 0.1, "origin": [1.0, 2.0, 0.0], "negate": 0,
              "occupied_thresh": 0.65, "free_thresh": 0.196, **meta}
    (folder / "m.yaml").write_text(yaml.safe_dump(fields))
    return folder / "m.yaml"


def test_a_saved_map_is_map_savers_trinary_yaml_and_pgm_with_the_top_row_first(tmp_path):
    occ = sample_map()
    pgm = save_map(tmp_path / "out.yaml", occ, GRID)
    meta = yaml.safe_load((tmp_path / "out.yaml").read_text())
    assert meta == {"image": "out.pgm", "mode": "trinary", "resolution": 0.05, "origin": [-0.5, -0.25, 0.0],
                    "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    assert pgm == tmp_path / "out.pgm"
    data = pgm.read_bytes()
    header = b"P5\n7 5\n255\n"
    assert data.startswith(header) and len(data) == len(header) + 35
    image = np.frombuffer(data[len(header):], np.uint8).reshape(5, 7)
    expected = np.select([occ == 100, occ == 0], [0, 254], 205)[::-1]  # image row 0 = the grid's top row
    assert np.array_equal(image, expected)


def test_a_saved_map_loads_back_cell_for_cell_on_its_grid(tmp_path):
    occ = sample_map()
    save_map(tmp_path / "out.yaml", occ, GRID)
    m = load_map(tmp_path / "out.yaml")
    assert m.grid == GRID and m.yaw_rad == 0.0
    assert m.occ.dtype == np.int8 and np.array_equal(m.occ, occ)
    assert np.array_equal(static_layer(tmp_path / "out.yaml", GRID), occ)


def test_loading_follows_map_servers_trinary_thresholds_and_negate(tmp_path):
    # p = (255 - v) / 255: 0 -> 1.0, 80 -> 0.686 (> 0.65), 100 -> 0.608 (between), 205 -> 0.196 (not
    # below 0.196), 210 -> 0.176, 254 -> 0.004
    pixels = np.array([[0, 80, 100, 205, 210, 254]])
    assert load_map(write_map(tmp_path, pixels)).occ.tolist() == [[100, 100, -1, -1, 0, 0]]
    # Nav2 map_saver's free_thresh 0.25 reads its own unknown (205) as free: why 0.196 is written
    assert load_map(write_map(tmp_path, pixels, free_thresh=0.25)).occ.tolist() == [[100, 100, -1, 0, 0, 0]]
    # negate: p = v / 255
    assert load_map(write_map(tmp_path, pixels, negate=1)).occ.tolist() == [[0, -1, -1, 100, 100, 100]]


def test_a_loaded_map_keeps_its_origin_resolution_and_yaw(tmp_path):
    m = load_map(write_map(tmp_path, np.full((2, 3), 254), origin=[1.0, 2.0, 0.5], resolution=0.2))
    assert m.grid == GridSpec(0.2, (1.0, 2.0), 3, 2) and m.yaw_rad == 0.5


@pytest.mark.parametrize("meta, message", [
    ({"resolution": "fine"}, "resolution: expected a number"),
    ({"resolution": -0.1}, "resolution: expected a positive number"),
    ({"origin": [1.0, 2.0]}, "origin: expected [x, y, yaw]"),
    ({"mode": "scale"}, "only trinary maps are read"),
    ({"negate": 2}, "negate: expected 0 or 1"),
    ({"free_thresh": 0.9}, "free_thresh <= occupied_thresh"),
    ({"image": "missing.pgm"}, "cannot read the map image"),
])
def test_a_malformed_map_yaml_is_one_line_naming_the_problem(tmp_path, meta, message):
    with pytest.raises(ConfigError) as err:
        load_map(write_map(tmp_path, np.zeros((2, 2)), **meta))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_missing_or_non_map_file_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match="cannot read the map"):
        load_map(tmp_path / "none.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="not a map YAML"):
        load_map(tmp_path / "list.yaml")
    (tmp_path / "partial.yaml").write_text("image: m.pgm\nresolution: 0.05\n")
    with pytest.raises(ConfigError, match="missing origin, occupied_thresh, free_thresh"):
        load_map(tmp_path / "partial.yaml")
    (tmp_path / "bad.yaml").write_text("image: [unclosed\n")
    with pytest.raises(ConfigError, match="not a map YAML"):
        load_map(tmp_path / "bad.yaml")


def test_a_malformed_pgm_is_one_line(tmp_path):
    (tmp_path / "ascii.pgm").write_bytes(b"P2\n2 1\n255\n0 254\n")
    with pytest.raises(ConfigError, match="not a binary PGM"):
        read_pgm(tmp_path / "ascii.pgm")
    (tmp_path / "short.pgm").write_bytes(b"P5\n4 4\n255\n" + bytes(10))
    with pytest.raises(ConfigError, match="a 4 x 4 PGM holds 10 bytes"):
        read_pgm(tmp_path / "short.pgm")
    (tmp_path / "deep.pgm").write_bytes(b"P5\n1 1\n65535\n" + bytes(2))
    with pytest.raises(ConfigError, match="only 8-bit"):
        read_pgm(tmp_path / "deep.pgm")


def test_resampling_moves_the_cells_by_the_difference_of_the_origins(tmp_path):
    occ = sample_map()
    save_map(tmp_path / "out.yaml", occ, GRID)
    m = load_map(tmp_path / "out.yaml")
    # a grid two cells further right and one up: its cell (c, r) is the map's (c + 2, r + 1)
    shifted = GridSpec(0.05, (-0.5 + 0.1, -0.25 + 0.05), 7, 5)
    out = resample(m, shifted)
    assert np.array_equal(out[:4, :5], occ[1:, 2:])
    assert (out[4:, :] == -1).all() and (out[:, 5:] == -1).all()


def test_resampling_turns_a_map_with_a_yaw(tmp_path):
    # a 1 x 2 cell map turned a quarter turn about its origin runs up the y axis from it
    (tmp_path / "m.pgm").write_bytes(b"P5\n2 1\n255\n" + bytes([0, 254]))
    (tmp_path / "m.yaml").write_text(yaml.safe_dump({
        "image": "m.pgm", "resolution": 1.0, "origin": [0.0, 0.0, math.pi / 2],
        "occupied_thresh": 0.65, "free_thresh": 0.196}))
    out = resample(load_map(tmp_path / "m.yaml"), GridSpec(1.0, (-1.0, 0.0), 1, 2))
    assert out[:, 0].tolist() == [100, 0]  # the cell at (-0.5, 0.5) is the map's first, (-0.5, 1.5) its second


def test_a_map_of_another_world_is_refused(tmp_path):
    save_map(tmp_path / "out.yaml", sample_map(), GRID)
    with pytest.raises(ConfigError, match="no known cell on the scenario's grid"):
        resample(load_map(tmp_path / "out.yaml"), GridSpec(0.05, (50.0, 50.0), 10, 10))


def test_the_digest_is_of_the_yaml_and_the_image(tmp_path):
    occ = sample_map()
    save_map(tmp_path / "a.yaml", occ, GRID)
    first = digest(load_map(tmp_path / "a.yaml"))
    assert first.startswith("sha256:") and len(first) == 7 + 64
    assert digest(load_map(tmp_path / "a.yaml")) == first
    occ[0, 0] = 100 if occ[0, 0] != 100 else 0
    save_map(tmp_path / "a.yaml", occ, GRID)
    assert digest(load_map(tmp_path / "a.yaml")) != first
