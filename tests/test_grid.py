import pytest
import torch

from occbench.geometry.camera import pixel_rays, project_points
from occbench.geometry.grid import GridSpec


def test_semantickitti_preset_matches_the_official_grid():
    grid = GridSpec.preset("semantickitti")
    assert grid.shape == (256, 256, 32)
    assert grid.upper == pytest.approx((51.2, 25.6, 4.4))
    # Voxel (0,0,0) is centred half a voxel inside the lower corner.
    assert grid.centers()[0, 0, 0].tolist() == pytest.approx([0.1, -25.5, -1.9])


def test_occ3d_preset_and_world_index_round_trip():
    grid = GridSpec.preset("occ3d_nuscenes")
    assert grid.shape == (200, 200, 16)
    idx = torch.tensor([[0, 0, 0], [199, 199, 15], [100, 37, 8]])
    centers = grid.centers()[idx[:, 0], idx[:, 1], idx[:, 2]]
    assert torch.equal(grid.world_to_index(centers), idx)
    # A point just below the upper corner falls in the last voxel; the corner itself is outside.
    inside = grid.world_to_index(torch.tensor([[39.99, 39.99, 5.39]]))
    assert inside.tolist() == [[199, 199, 15]]
    assert not grid.contains(grid.world_to_index(torch.tensor([[40.0, 0.0, 0.0]]))).item()


def test_centers_and_coarsen():
    grid = GridSpec((0, -1, 0), 0.5, (4, 4, 2))
    centers = grid.centers()
    assert centers.shape == (4, 4, 2, 3)
    assert centers[3, 0, 1].tolist() == pytest.approx([1.75, -0.75, 0.75])
    coarse = grid.coarsen(2)
    assert coarse.shape == (2, 2, 1) and coarse.voxel_size == (1.0, 1.0, 1.0) and coarse.upper == grid.upper


def test_from_extent_and_bad_input():
    assert GridSpec.from_extent((0, -25.6, -2), (51.2, 25.6, 4.4), 0.8).shape == (64, 64, 8)
    with pytest.raises(ValueError, match="does not divide"):
        GridSpec.from_extent((0, 0, 0), (1, 1, 1), 0.3)
    with pytest.raises(ValueError, match="shape"):
        GridSpec((0, 0, 0), 1.0, (4, 0, 2))
    with pytest.raises(KeyError, match="unknown grid preset"):
        GridSpec.preset("kitti")


def test_projection_of_a_hand_placed_point():
    K = torch.tensor([[100.0, 0, 50], [0, 100.0, 20], [0, 0, 1]])
    # Ego x forward, y left, z up → camera x right (= −y), y down (= −z), z forward (= x).
    cam_from_ego = torch.tensor([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]])
    uv, depth = project_points(torch.tensor([[10.0, -1.0, 0.5]]), K, cam_from_ego)
    assert depth.item() == pytest.approx(10.0)
    assert uv[0].tolist() == pytest.approx([50 + 100 * 1 / 10, 20 - 100 * 0.5 / 10])
    rays = pixel_rays(K, 40, 100)
    # The ray of pixel (row 20, col 60) passes through its centre (60.5, 20.5) at depth 1.
    assert rays[20, 60].tolist() == pytest.approx([(60.5 - 50) / 100, (20.5 - 20) / 100, 1.0], abs=1e-6)
