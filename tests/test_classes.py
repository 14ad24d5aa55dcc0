"""Class tables: hand-checked entries from the reference notes and the official yaml files."""

from __future__ import annotations

import numpy as np
import pytest

from occbench.data.classes import KITTI360, OCC3D_NUSCENES, SEMANTIC_KITTI, ClassTable, get_table


def test_counts_and_special_indices():
    assert SEMANTIC_KITTI.num_classes == 20
    assert KITTI360.num_classes == 19
    assert OCC3D_NUSCENES.num_classes == 18
    assert (SEMANTIC_KITTI.empty_index, SEMANTIC_KITTI.free_index) == (0, None)
    assert (KITTI360.empty_index, KITTI360.free_index) == (0, None)
    assert (OCC3D_NUSCENES.empty_index, OCC3D_NUSCENES.free_index) == (None, 17)
    assert OCC3D_NUSCENES.names[17] == "free" and OCC3D_NUSCENES.names[0] == "others"
    for table in (SEMANTIC_KITTI, KITTI360, OCC3D_NUSCENES):
        assert table.ignore_index == 255
        assert table.colors.shape == (table.num_classes, 3) and table.colors.dtype == np.uint8
        assert len(set(table.names)) == table.num_classes


def test_semantic_kitti_names_and_maps():
    assert SEMANTIC_KITTI.names[1] == "car" and SEMANTIC_KITTI.names[19] == "traffic-sign"
    assert SEMANTIC_KITTI.names[9] == "road" and SEMANTIC_KITTI.names[15] == "vegetation"
    lm = SEMANTIC_KITTI.learning_map
    assert lm[252] == 1  # moving-car -> car
    assert lm[255] == 8  # raw 255 is moving-motorcyclist, not the ignore value
    assert lm[60] == 9  # lane-marking -> road
    assert lm[259] == 5 and lm[13] == 5  # moving other-vehicle, bus -> other-vehicle
    assert len(lm) == 34
    inv = SEMANTIC_KITTI.learning_map_inv
    for c in range(SEMANTIC_KITTI.num_classes):
        assert lm[inv[c]] == c
    assert inv[5] == 20 and inv[19] == 81
    np.testing.assert_array_equal(SEMANTIC_KITTI.inverse_lut()[[0, 1, 9, 19]], [0, 10, 40, 81])


def test_semantic_kitti_completion_lut():
    lut = SEMANTIC_KITTI.remap_lut()
    assert lut.shape == (65536,) and lut.dtype == np.uint8
    assert lut[0] == 0  # only raw 0 is empty
    assert lut[1] == lut[52] == lut[99] == 255  # outlier, other-structure, other-object -> ignore
    assert lut[252] == 1 and lut[255] == 8 and lut[81] == 19
    assert lut[2] == lut[300] == lut[65535] == 255  # ids absent from the map
    plain = SEMANTIC_KITTI.remap_lut(completion=False)
    assert plain[1] == plain[52] == plain[99] == plain[300] == 0 and plain[252] == 1
    raw = np.array([[0, 10, 252, 1], [40, 60, 99, 81]], dtype=np.uint16)
    np.testing.assert_array_equal(lut[raw], [[0, 1, 1, 255], [9, 9, 255, 19]])
    # Writing train-id predictions back in raw ids and reading them again is the identity.
    train = np.arange(20)
    np.testing.assert_array_equal(lut[SEMANTIC_KITTI.inverse_lut()[train]], train)


def test_semantic_kitti_frequencies_reproduce_published_weights():
    freq = SEMANTIC_KITTI.frequencies
    assert freq[0] == 5.41773033e9 and freq[15] == 1.58442623e8 and freq[19] == 3.34146e5
    assert freq.sum() == pytest.approx(5.82e9, rel=2e-3)
    # MonoScene weights 1/ln(f + 0.001), as listed in the reference note.
    published = [0.0446, 0.0603, 0.0852, 0.0856, 0.0747, 0.0734, 0.0801, 0.0796, 0.0818, 0.0557,
                 0.0653, 0.0568, 0.0683, 0.0560, 0.0603, 0.0530, 0.0688, 0.0574, 0.0716, 0.0786]  # fmt: skip
    np.testing.assert_allclose(1 / np.log(freq + 0.001), published, atol=5e-5)


def test_semantic_kitti_colors():
    assert tuple(SEMANTIC_KITTI.colors[1]) == (100, 150, 245)  # car
    assert tuple(SEMANTIC_KITTI.colors[5]) == (100, 80, 250)  # other-vehicle as MonoScene draws it
    assert tuple(SEMANTIC_KITTI.colors[13]) == (255, 200, 0)  # building
    assert tuple(SEMANTIC_KITTI.colors[19]) == (255, 0, 0)  # traffic-sign
    with pytest.raises(ValueError):
        SEMANTIC_KITTI.colors[0, 0] = 1  # tables are read-only


def test_kitti360_table():
    assert KITTI360.names[7] == "road" and KITTI360.names[17] == "other-structure"
    assert KITTI360.names[18] == "other-object"
    lm, inv = KITTI360.learning_map, KITTI360.learning_map_inv
    assert lm[52] == 17 and lm[99] == 18 and lm[252] == 1
    assert lm[31] == lm[32] == lm[71] == lm[253] == lm[255] == 0
    for c in range(KITTI360.num_classes):
        assert lm[inv[c]] == c
    lut = KITTI360.remap_lut()
    assert lut[0] == 0 and lut[71] == 255 and lut[52] == 17 and lut[60] == 7
    assert KITTI360.frequencies[0] == 2264087502 and KITTI360.frequencies[13] == 295883213
    assert KITTI360.frequencies[18] == 1950115
    # SSCBench kitti360.yaml color_map (BGR, by raw id) of a few learning_map_inv ids.
    bgr = {10: (245, 150, 100), 20: (255, 0, 0), 52: (0, 150, 255), 72: (80, 240, 150), 99: (255, 255, 50)}
    for raw, colour in bgr.items():
        train = lm[raw]
        assert tuple(KITTI360.colors[train]) == colour[::-1]


def test_occ3d_table():
    assert OCC3D_NUSCENES.names[4] == "car" and OCC3D_NUSCENES.names[11] == "driveable_surface"
    assert OCC3D_NUSCENES.names[16] == "vegetation"
    assert tuple(OCC3D_NUSCENES.colors[4]) == (255, 158, 0)
    assert tuple(OCC3D_NUSCENES.colors[10]) == (255, 99, 71)
    assert OCC3D_NUSCENES.frequencies is None
    assert OCC3D_NUSCENES.learning_map is None
    with pytest.raises(ValueError, match="learning_map"):
        OCC3D_NUSCENES.remap_lut()


def test_get_table():
    assert get_table("semantickitti") is SEMANTIC_KITTI
    assert get_table("SemanticKITTI") is SEMANTIC_KITTI
    assert get_table("semantic_kitti") is SEMANTIC_KITTI
    assert get_table("kitti360") is KITTI360
    assert get_table("occ3d_nuscenes") is OCC3D_NUSCENES
    assert get_table("occ3d-nuscenes") is OCC3D_NUSCENES
    with pytest.raises(KeyError, match="semantickitti"):
        get_table("nyu")


def test_class_table_validation():
    with pytest.raises(ValueError, match="colors"):
        ClassTable("t", ("a", "b"), [(0, 0, 0)], None, 0, None)
    with pytest.raises(ValueError, match="frequencies"):
        ClassTable("t", ("a", "b"), [(0, 0, 0)] * 2, [1.0], 0, None)
    with pytest.raises(ValueError, match="empty_index"):
        ClassTable("t", ("a", "b"), [(0, 0, 0)] * 2, None, 2, None)
    with pytest.raises(ValueError, match="ignore_index"):
        ClassTable("t", ("a", "b"), [(0, 0, 0)] * 2, None, 0, None, ignore_index=1)
    with pytest.raises(ValueError, match="learning_map"):
        ClassTable("t", ("a", "b"), [(0, 0, 0)] * 2, None, 0, None, learning_map={0: 0})
