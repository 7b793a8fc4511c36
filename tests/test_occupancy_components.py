"""Connected components of voxel masks under 6-, 18- and 26-neighbourhoods."""

import numpy as np
import pytest

from adr1.occupancy import component_sizes, connected_components


def test_corner_touching_voxels_are_one_component_with_26_and_two_with_6():
    mask = np.zeros((4, 4, 4), dtype=bool)
    mask[1, 1, 1] = mask[2, 2, 2] = True
    labels, count = connected_components(mask)
    assert count == 1 and labels.dtype == np.int32 and labels[1, 1, 1] == labels[2, 2, 2] == 1
    assert connected_components(mask, connectivity=18)[1] == 2
    labels6, count6 = connected_components(mask, connectivity=6)
    assert count6 == 2 and labels6[1, 1, 1] != labels6[2, 2, 2]


def test_edge_touching_voxels_join_under_18():
    mask = np.zeros((3, 3, 3), dtype=bool)
    mask[0, 0, 0] = mask[1, 1, 0] = True
    assert connected_components(mask, connectivity=18)[1] == 1
    assert connected_components(mask, connectivity=6)[1] == 2


def test_component_sizes():
    mask = np.zeros((6, 6, 2), dtype=bool)
    mask[0:2, 0:3, 0] = True  # 6 voxels
    mask[4, 4, :] = True  # 2 voxels
    labels, count = connected_components(mask)
    assert count == 2
    assert sorted(component_sizes(labels, count).tolist()) == [2, 6]
    assert component_sizes(*connected_components(np.zeros((2, 2, 2), dtype=bool))).size == 0


def test_bad_input():
    with pytest.raises(ValueError, match="bool"):
        connected_components(np.zeros((2, 2, 2), dtype=np.uint8))
    with pytest.raises(ValueError, match="connectivity"):
        connected_components(np.zeros((2, 2, 2), dtype=bool), connectivity=8)
