"""Class tables of the three benchmarks: names, colours, voxel frequencies and label maps.

Sources (transcribed; repositories and commits in ``docs/datasets.md`` "Class tables" and "Sources"):

- SemanticKITTI SSC: ``learning_map`` / ``learning_map_inv`` of the SemanticKITTI API
  ``config/semantic-kitti.yaml``; class names and voxel frequencies of MonoScene ``params.py``; RGB
  colours by train id as MonoScene draws them (the API's BGR ``color_map`` converted, except
  other-vehicle, which MonoScene draws with the bus colour).
- SSCBench-KITTI-360: SSCBench ``dataset/configs/kitti360.yaml`` (label maps, BGR ``color_map`` of each
  train id's ``learning_map_inv`` raw id converted to RGB) and SSCBench/Symphonies voxel frequencies.
- Occ3D-nuScenes: class order of CVPR23-Occ / GaussTR ``NuScenesOccDataset.METAINFO``; colours of the
  nuScenes-lidarseg devkit palette (``utils/color_map.py``), which GaussTR's visualiser uses. The
  references give no voxel frequencies for Occ3D-nuScenes, so ``frequencies`` is ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Raw label ids are uint16 in the .label files; a LUT over all of them never indexes out of range.
_RAW_ID_RANGE = 1 << 16


@dataclass(frozen=True, eq=False)
class ClassTable:
    """The classes of one dataset in train-id order.

    Args:
        name: dataset name (the ``GridSpec.preset`` name).
        names: ``C`` class names; index = train id.
        colors: ``[C, 3]`` RGB colours (uint8).
        frequencies: ``[C]`` training-split voxel counts, or ``None`` where the sources give none.
        empty_index: the empty class of the SSC protocol (``None`` for Occ3D).
        free_index: the free class of the Occ3D protocol (``None`` for SSC datasets).
        ignore_index: label value excluded from losses and metrics.
        learning_map: raw label id -> train id, as in the dataset's yaml (``None`` where not defined).
        learning_map_inv: train id -> raw label id (the id written to official prediction files).
    """

    name: str
    names: tuple[str, ...]
    colors: np.ndarray
    frequencies: np.ndarray | None
    empty_index: int | None
    free_index: int | None
    ignore_index: int = 255
    learning_map: dict[int, int] | None = None
    learning_map_inv: dict[int, int] | None = None

    def __post_init__(self) -> None:
        names = tuple(self.names)
        num = len(names)
        colors = np.array(self.colors, dtype=np.uint8)
        if colors.shape != (num, 3):
            raise ValueError(f"{self.name}: colors must be [{num}, 3], got {colors.shape}")
        colors.flags.writeable = False
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "colors", colors)
        if self.frequencies is not None:
            freq = np.array(self.frequencies, dtype=np.float64)
            if freq.shape != (num,):
                raise ValueError(f"{self.name}: frequencies must be [{num}], got {freq.shape}")
            freq.flags.writeable = False
            object.__setattr__(self, "frequencies", freq)
        for field_name in ("empty_index", "free_index"):
            index = getattr(self, field_name)
            if index is not None and not 0 <= index < num:
                raise ValueError(f"{self.name}: {field_name}={index} is not a class index in [0, {num})")
        if 0 <= self.ignore_index < num:
            raise ValueError(f"{self.name}: ignore_index={self.ignore_index} collides with a class index")
        if (self.learning_map is None) != (self.learning_map_inv is None):
            raise ValueError(f"{self.name}: give both learning_map and learning_map_inv, or neither")
        if self.learning_map is not None and self.learning_map_inv is not None:
            if sorted(self.learning_map_inv) != list(range(num)):
                raise ValueError(f"{self.name}: learning_map_inv must have one entry per class 0..{num - 1}")
            bad = {
                k: v for k, v in self.learning_map.items() if not (0 <= k < _RAW_ID_RANGE and 0 <= v < num)
            }
            if bad:
                raise ValueError(f"{self.name}: learning_map entries out of range: {bad}")

    @property
    def num_classes(self) -> int:
        return len(self.names)

    def remap_lut(self, completion: bool = True) -> np.ndarray:
        """Look-up table raw label id -> train id over every uint16 raw id.

        Args:
            completion: build the official SSC completion LUT (SemanticKITTI ``evaluate_completion.py``):
                every raw id that ``learning_map`` sends to 0, and every raw id absent from it, becomes
                ``ignore_index``; only raw 0 stays 0 (empty). With ``False`` the plain yaml map, where
                unknown raw ids map to 0 like the official LUT's zero fill.

        Returns:
            ``[65536]`` uint8; index it with the raw uint16 labels.
        """
        if self.learning_map is None:
            raise ValueError(f"{self.name} has no learning_map (no raw label ids to remap)")
        lut = np.zeros(_RAW_ID_RANGE, dtype=np.uint8)
        lut[list(self.learning_map)] = list(self.learning_map.values())
        if completion:
            lut[lut == 0] = self.ignore_index
            lut[0] = 0
        return lut

    def inverse_lut(self) -> np.ndarray:
        """``[C]`` uint16 train id -> raw label id, for writing predictions in the official raw id space."""
        if self.learning_map_inv is None:
            raise ValueError(f"{self.name} has no learning_map_inv")
        return np.array([self.learning_map_inv[c] for c in range(self.num_classes)], dtype=np.uint16)


SEMANTIC_KITTI = ClassTable(
    name="semantickitti",
    names=(
        "empty", "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "bicyclist",
        "motorcyclist", "road", "parking", "sidewalk", "other-ground", "building", "fence", "vegetation",
        "trunk", "terrain", "pole", "traffic-sign",
    ),
    colors=[
        (0, 0, 0), (100, 150, 245), (100, 230, 245), (30, 60, 150), (80, 30, 180), (100, 80, 250),
        (255, 30, 30), (255, 40, 200), (150, 30, 90), (255, 0, 255), (255, 150, 255), (75, 0, 75),
        (175, 0, 75), (255, 200, 0), (255, 120, 50), (0, 175, 0), (135, 60, 0), (150, 240, 80),
        (255, 240, 150), (255, 0, 0),
    ],
    frequencies=[
        5.41773033e09, 1.57835390e07, 1.25136e05, 1.18809e05, 6.46799e05, 8.21951e05, 2.62978e05,
        2.83696e05, 2.04750e05, 6.16887030e07, 4.502961e06, 4.48836500e07, 2.269923e06, 5.68402180e07,
        1.57196520e07, 1.58442623e08, 2.061623e06, 3.69705220e07, 1.151988e06, 3.34146e05,
    ],
    empty_index=0,
    free_index=None,
    learning_map={
        0: 0, 1: 0, 10: 1, 11: 2, 13: 5, 15: 3, 16: 5, 18: 4, 20: 5, 30: 6, 31: 7, 32: 8, 40: 9, 44: 10,
        48: 11, 49: 12, 50: 13, 51: 14, 52: 0, 60: 9, 70: 15, 71: 16, 72: 17, 80: 18, 81: 19, 99: 0,
        252: 1, 253: 7, 254: 6, 255: 8, 256: 5, 257: 5, 258: 4, 259: 5,
    },
    learning_map_inv={
        0: 0, 1: 10, 2: 11, 3: 15, 4: 18, 5: 20, 6: 30, 7: 31, 8: 32, 9: 40, 10: 44, 11: 48, 12: 49,
        13: 50, 14: 51, 15: 70, 16: 71, 17: 72, 18: 80, 19: 81,
    },
)

KITTI360 = ClassTable(
    name="kitti360",
    names=(
        "empty", "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person", "road", "parking",
        "sidewalk", "other-ground", "building", "fence", "vegetation", "terrain", "pole", "traffic-sign",
        "other-structure", "other-object",
    ),
    colors=[
        (0, 0, 0), (100, 150, 245), (100, 230, 245), (30, 60, 150), (80, 30, 180), (0, 0, 255),
        (255, 30, 30), (255, 0, 255), (255, 150, 255), (75, 0, 75), (175, 0, 75), (255, 200, 0),
        (255, 120, 50), (0, 175, 0), (150, 240, 80), (255, 240, 150), (255, 0, 0), (255, 150, 0),
        (50, 255, 255),
    ],
    frequencies=[
        2264087502, 20098728, 104972, 96297, 1149426, 4051087, 125103, 105540713, 16292249, 45297267,
        14454132, 110397082, 6766219, 295883213, 50037503, 1561069, 406330, 30516166, 1950115,
    ],
    empty_index=0,
    free_index=None,
    learning_map={
        0: 0, 1: 0, 10: 1, 11: 2, 13: 5, 15: 3, 16: 5, 18: 4, 20: 5, 30: 6, 31: 0, 32: 0, 40: 7, 44: 8,
        48: 9, 49: 10, 50: 11, 51: 12, 52: 17, 60: 7, 70: 13, 71: 0, 72: 14, 80: 15, 81: 16, 99: 18,
        252: 1, 253: 0, 254: 6, 255: 0, 256: 5, 257: 5, 258: 4, 259: 5,
    },
    learning_map_inv={
        0: 0, 1: 10, 2: 11, 3: 15, 4: 18, 5: 20, 6: 30, 7: 40, 8: 44, 9: 48, 10: 49, 11: 50, 12: 51,
        13: 70, 14: 72, 15: 80, 16: 81, 17: 52, 18: 99,
    },
)

OCC3D_NUSCENES = ClassTable(
    name="occ3d_nuscenes",
    names=(
        "others", "barrier", "bicycle", "bus", "car", "construction_vehicle", "motorcycle", "pedestrian",
        "traffic_cone", "trailer", "truck", "driveable_surface", "other_flat", "sidewalk", "terrain",
        "manmade", "vegetation", "free",
    ),
    # Free is never drawn; white is this project's choice so that the table has a colour per class.
    colors=[
        (0, 0, 0), (112, 128, 144), (220, 20, 60), (255, 127, 80), (255, 158, 0), (233, 150, 70),
        (255, 61, 99), (0, 0, 230), (47, 79, 79), (255, 140, 0), (255, 99, 71), (0, 207, 191),
        (175, 0, 75), (75, 0, 75), (112, 180, 60), (222, 184, 135), (0, 175, 0), (255, 255, 255),
    ],
    frequencies=None,
    empty_index=None,
    free_index=17,
)

_TABLES: dict[str, ClassTable] = {t.name: t for t in (SEMANTIC_KITTI, KITTI360, OCC3D_NUSCENES)}
_ALIASES: dict[str, str] = {
    "semantic_kitti": "semantickitti",
    "sscbench_kitti360": "kitti360",
    "kitti_360": "kitti360",
    "occ3d": "occ3d_nuscenes",
}


def get_table(name: str) -> ClassTable:
    """The class table of ``semantickitti``, ``kitti360`` or ``occ3d_nuscenes`` (a few aliases accepted)."""
    key = name.lower().replace("-", "_")
    key = _ALIASES.get(key, key)
    if key not in _TABLES:
        raise KeyError(f"unknown dataset {name!r}; expected one of {sorted(_TABLES)}")
    return _TABLES[key]
