"""processes/mapper/shell.py: the map pictures laid on the floor of the top-down view."""

import numpy as np

from zenav.processes.mapper.shell import grid_image


def test_grid_image_is_north_up_with_unknown_grey_free_white_occupied_black():
    values = np.full((2, 3), -1, dtype=np.int8)  # row 0 is the grid's south row
    values[0, 0], values[1, 2] = 0, 100
    img = grid_image(values)
    assert img.shape == (2, 3) and img.dtype == np.uint8
    assert img[1, 0] == 255  # the south-west free cell is the picture's bottom-left pixel
    assert img[0, 2] == 0  # the north-east occupied cell its top-right one
    assert img[0, 0] == 160  # unknown
