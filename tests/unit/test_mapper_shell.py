"""processes/mapper/shell.py: the pixels of the map pictures logged to Rerun."""

import numpy as np

from zenav.common.grid import GridSpec
from zenav.processes.mapper.shell import image_pixels


def test_image_pixels_put_a_world_point_on_its_cell_in_the_north_up_picture():
    g = GridSpec(0.05, (-0.5, -0.5), 300, 200)
    px = image_pixels(g, np.array([[-0.5, -0.5], [1.02, 2.02]]))
    assert px[0].tolist() == [0.0, 200.0]  # south-west corner: left, bottom
    col, row = g.to_cell(np.array([[1.02, 2.02]]))[0]
    assert int(px[1, 0]) == col and int(px[1, 1]) == g.height - 1 - row
