"""The qualitative figure of one sample: its input image(s) above the ground truth and the prediction rendered in
3-D from the same viewpoint, with the class and visibility legend (the papers' qualitative figures).

The figure is one pixel array: each render is pasted 1:1 (a render's pixels are the figure's pixels at
``SampleFigure.panels``) and the text is drawn beside them with Pillow in matplotlib's DejaVu Sans. Pillow
rather than a matplotlib figure because the figure is drawn at every validation: matplotlib resamples the
pasted array and lays out every string, tens of times the cost of Pillow's text at the smoke figure's size.
No display is needed.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from lightning.fabric.utilities.apply_func import move_data_to_device
from matplotlib import font_manager
from PIL import Image, ImageDraw, ImageFont
from torch.utils.data import DataLoader

from occbench.data.info import DatasetInfo
from occbench.errors import ConfigError
from occbench.geometry.grid import GridSpec
from occbench.geometry.visibility import OCCLUDED, VISIBLE
from occbench.utils.io import atomic_write
from occbench.viz.images import class_colors
from occbench.viz.voxels import VISIBILITY_NAMES, drawn_voxels, render_voxels, style_colors, view_camera

MARGIN, GAP, TILE_GAP = 8, 8, 2
TEXT_BAND, LEGEND_ROW, SWATCH, LEGEND_COLUMN, FONT_SIZE = 18, 16, 12, 150, 11


@dataclass
class SampleFigure:
    """A composed figure.

    Attributes:
        image: ``[H, W, 3]`` uint8, text included (TensorBoard's ``HWC`` layout).
        panels: name (``input``, ``ground truth``, ``prediction``) → ``(top, left, height, width)`` in pixels.
        K, cam_from_ego: the camera of the 3-D renders (``[3, 3]``, ``[4, 4]``).
    """

    image: np.ndarray
    panels: dict[str, tuple[int, int, int, int]] = field(default_factory=dict)
    K: torch.Tensor | None = None
    cam_from_ego: torch.Tensor | None = None

    def save(self, path: str | Path) -> Path:
        """Write the figure as a PNG atomically (``occbench.utils.io.atomic_write``)."""
        return atomic_write(path, lambda handle: Image.fromarray(self.image).save(handle, format="PNG"))


@lru_cache(maxsize=2)
def font(bold: bool = False) -> ImageFont.FreeTypeFont:
    """matplotlib's DejaVu Sans (shipped with matplotlib) at ``FONT_SIZE`` pixels."""
    props = font_manager.FontProperties(family="DejaVu Sans", weight="bold" if bold else "normal")
    return ImageFont.truetype(font_manager.findfont(props, fallback_to_default=True), FONT_SIZE)


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """``[3, H, W]`` float in ``[0, 1]`` → ``[H, W, 3]`` uint8."""
    return (image.detach().float().cpu().clamp(0, 1) * 255).round().byte().permute(1, 2, 0).numpy()


def resize_to_width(image: torch.Tensor, width: int) -> torch.Tensor:
    """``[3, h, w]`` → ``[3, round(h·width/w), width]`` (bilinear, antialiased when shrinking)."""
    height = max(1, round(image.shape[1] * width / image.shape[2]))
    return F.interpolate(image[None].float(), size=(height, width), mode="bilinear", antialias=True,
                         align_corners=False)[0].clamp(0, 1)


def camera_layout(cam_from_ego: torch.Tensor | None, views: int) -> list[list[int]]:
    """Rows of camera indices for the input mosaic: one row for one camera; otherwise the cameras looking
    forward (optical axis within 90° of ego +x) from left to right, above those looking back from left to right
    as seen from behind (the nuScenes figures' FRONT_LEFT FRONT FRONT_RIGHT / BACK_LEFT BACK BACK_RIGHT).

    Args:
        cam_from_ego: ``[V, 4, 4]`` or ``None`` (then the order as given, in rows of three).
    """
    if views == 1:
        return [[0]]
    if cam_from_ego is None:
        return [list(range(i, min(i + 3, views))) for i in range(0, views, 3)]
    forward = cam_from_ego[:, 2, :3].float().cpu()  # optical axes in ego coordinates
    yaw = torch.rad2deg(torch.atan2(forward[:, 1], forward[:, 0])).tolist()
    front = sorted((i for i in range(views) if abs(yaw[i]) <= 90), key=lambda i: -yaw[i])
    back = sorted((i for i in range(views) if abs(yaw[i]) > 90), key=lambda i: yaw[i] % 360)
    return [row for row in (front, back) if row]


def input_mosaic(images: torch.Tensor, cam_from_ego: torch.Tensor | None, width: int,
                 max_height: int) -> torch.Tensor:
    """``[V, 3, h, w]`` camera images → one ``[3, H, W]`` mosaic laid out by :func:`camera_layout`, as wide as
    ``width`` allows with ``H <= max_height``."""
    rows = camera_layout(cam_from_ego, images.shape[0])
    columns = max(len(row) for row in rows)
    aspect = images.shape[2] / images.shape[3]
    tile = (width - TILE_GAP * (columns - 1)) // columns
    tile = max(1, min(tile, int((max_height - TILE_GAP * (len(rows) - 1)) / len(rows) / aspect)))
    parts = []
    for k, row in enumerate(rows):
        if k:
            parts.append(torch.ones(3, TILE_GAP, columns * tile + TILE_GAP * (columns - 1)))
        tiles = [resize_to_width(images[i], tile) for i in row]
        line = torch.ones(3, tiles[0].shape[1], columns * tile + TILE_GAP * (columns - 1))
        start = (columns - len(row)) * (tile + TILE_GAP) // 2
        for j, img in enumerate(tiles):
            left = start + j * (tile + TILE_GAP)
            line[:, :, left:left + tile] = img
        parts.append(line)
    return torch.cat(parts, dim=1)


def sample_figure(images: torch.Tensor, target: torch.Tensor, pred: torch.Tensor | None, grid: GridSpec,
                  class_names: Sequence[str], colors: torch.Tensor, hidden: Iterable[int], ignore_index: int = 255,
                  visibility: torch.Tensor | None = None, cam_from_ego: torch.Tensor | None = None, title: str = "",
                  render_width: int = 320, elevation: float = 40.0, distance: float = 1.5) -> SampleFigure:
    """Compose the figure of one sample.

    Both renders use one camera (:func:`occbench.viz.voxels.view_camera`) and one ``visibility``; voxels the
    ground truth ignores (``ignore_index``: unknown) are left out of the prediction too, so that both show the
    same region. The legend lists the classes drawn in either render and, with ``visibility``, its styles.

    Args:
        images: ``[V, 3, h, w]`` input images in ``[0, 1]``.
        target: ``[X, Y, Z]`` ground-truth class ids; pred: ``[X, Y, Z]`` predicted ids, or ``None``.
        grid: the grid of ``target`` and ``pred``.
        class_names: ``C`` names; colors: ``[C, 3]`` uint8.
        hidden: classes never drawn (empty / free).
        visibility: ``[X, Y, Z]`` ``VISIBLE`` / ``OCCLUDED`` / ``OUT_OF_VIEW`` with respect to the input view.
        cam_from_ego: ``[V, 4, 4]`` of the input cameras (orders the mosaic), or ``None``.
        render_width: width of each render in pixels (its height follows from the grid's projection).
        elevation, distance: of the render camera (:func:`view_camera`).
    """
    hidden = tuple(hidden)
    K, pose, (height, width) = view_camera(grid, int(render_width), None, elevation, distance)
    target = target.detach().long()
    renders = {"ground truth": target}
    if pred is not None:
        if pred.shape != target.shape:
            raise ValueError(f"prediction {tuple(pred.shape)} must match the ground truth {tuple(target.shape)}")
        renders["prediction"] = torch.where(target == ignore_index, ignore_index, pred.detach().long().to(target))
    vis = None if visibility is None else visibility.to(target.device)
    rendered = {name: to_uint8(render_voxels(labels, grid, colors, K, pose, (height, width), hidden, ignore_index,
                                             vis)) for name, labels in renders.items()}

    row_width = len(rendered) * width + GAP * (len(rendered) - 1)
    mosaic = to_uint8(input_mosaic(images.detach().float().cpu(), cam_from_ego, row_width, height))
    present = sorted(set().union(*(torch.unique(labels[drawn_voxels(labels, hidden, ignore_index)]).tolist()
                                   for labels in renders.values())))
    legend = [(f"{c} {class_names[c]}", swatch(colors[c])) for c in present]
    if vis is not None:
        legend += [(VISIBILITY_NAMES[v], visibility_swatch(v)) for v in sorted(VISIBILITY_NAMES)]
    per_row = max(1, row_width // LEGEND_COLUMN)
    legend_rows = math.ceil(len(legend) / per_row)

    top_input = MARGIN + (TEXT_BAND if title else 0)
    top_labels = top_input + mosaic.shape[0] + GAP
    top_renders = top_labels + TEXT_BAND
    top_legend = top_renders + height + GAP
    canvas = np.full((top_legend + legend_rows * LEGEND_ROW + MARGIN, row_width + 2 * MARGIN, 3), 255, np.uint8)
    mosaic_left = MARGIN + (row_width - mosaic.shape[1]) // 2
    panels = {"input": (top_input, mosaic_left, mosaic.shape[0], mosaic.shape[1])}
    canvas[top_input:top_input + mosaic.shape[0], mosaic_left:mosaic_left + mosaic.shape[1]] = mosaic
    for k, (name, image) in enumerate(rendered.items()):
        left = MARGIN + k * (width + GAP)
        canvas[top_renders:top_renders + height, left:left + width] = image
        panels[name] = (top_renders, left, height, width)
    texts = [(MARGIN, MARGIN, title, True)] if title else []
    texts += [(panels[name][1], top_labels, name, False) for name in rendered]
    for k, (text, patch) in enumerate(legend):
        left = MARGIN + (k % per_row) * LEGEND_COLUMN
        top = top_legend + (k // per_row) * LEGEND_ROW
        canvas[top:top + SWATCH, left:left + SWATCH] = patch
        texts.append((left + SWATCH + 4, top - 1, text, False))

    picture = Image.fromarray(canvas)
    draw = ImageDraw.Draw(picture)
    fonts = {bold: font(bold) for bold in (False, True)}
    for left, top, text, bold in texts:
        draw.text((left, top), text, fill=(0, 0, 0), font=fonts[bold])
    return SampleFigure(np.asarray(picture).copy(), panels, K, pose)


def swatch(color: torch.Tensor) -> np.ndarray:
    """A ``SWATCH``-pixel square of a uint8 RGB colour."""
    return np.broadcast_to(np.asarray(color.cpu(), dtype=np.uint8), (SWATCH, SWATCH, 3))


def visibility_swatch(value: int) -> np.ndarray:
    """A square of a neutral grey in the style of visibility class ``value`` (the renders' styling)."""
    rows, cols = torch.meshgrid(torch.arange(SWATCH), torch.arange(SWATCH), indexing="ij")
    grey = torch.full((SWATCH * SWATCH, 3), 0.55)
    styled = style_colors(grey, torch.full((SWATCH * SWATCH,), value), rows.reshape(-1), cols.reshape(-1))
    return to_uint8(styled.T.reshape(3, SWATCH, SWATCH))


def hidden_classes(info: DatasetInfo) -> tuple[int, ...]:
    """The class a dataset's protocol treats as unoccupied: ``empty_index`` (SSC) or ``free_index`` (Occ3D)."""
    index = info.empty_index if info.metric == "ssc" else info.free_index
    return () if index is None else (index,)


def sample_visibility(batch: Mapping, index: int = 0) -> torch.Tensor | None:
    """``[X, Y, Z]`` visibility classes of sample ``index`` of a batch: its ``visibility`` key (ground truth of
    the synthetic data), else its Occ3D ``camera_mask`` (observed → visible, the rest → occluded: the mask does
    not tell occluded from out of view), else ``None``."""
    if "visibility" in batch:
        return batch["visibility"][index]
    if "camera_mask" in batch:
        mask = batch["camera_mask"][index].bool()
        return torch.where(mask, VISIBLE, OCCLUDED).to(torch.uint8)
    return None


def batch_figure(batch: Mapping, pred: torch.Tensor | None, info: DatasetInfo, index: int = 0, title: str = "",
                 **options) -> SampleFigure:
    """:func:`sample_figure` of sample ``index`` of a collated batch (keys of the data contract: ``img``
    ``[B, V, 3, H, W]``, ``voxel_label`` ``[B, X, Y, Z]``, optional ``visibility`` / ``camera_mask``,
    ``cam_from_ego``).

    Args:
        pred: ``[B, X, Y, Z]`` predictions (e.g. a stage's ``predict_voxels(batch)``), or ``None``.
        options: ``render_width``, ``elevation``, ``distance`` of :func:`sample_figure`.
    """
    cams = batch.get("cam_from_ego")
    return sample_figure(
        batch["img"][index], batch["voxel_label"][index], None if pred is None else pred[index], info.grid,
        info.class_names, class_colors(info.class_names), hidden_classes(info), info.ignore_index,
        sample_visibility(batch, index), None if cams is None else cams[index], title, **options)


def loader_sample(loader: DataLoader, index: int, key: str) -> dict:
    """Sample ``index`` of a dataloader's dataset as a batch of one (the loader's own collate).

    Raises:
        ConfigError: ``index`` is not a sample of the split (the message names ``key``).
    """
    size = len(loader.dataset)
    if not 0 <= index < size:
        raise ConfigError(f"{key}={index}: the split has {size} samples (0..{size - 1})")
    return loader.collate_fn([loader.dataset[index]])


def predict_figure(stage: torch.nn.Module, batch: Mapping, info: DatasetInfo, title: str = "",
                   **options) -> SampleFigure:
    """:func:`batch_figure` of the first sample of ``batch`` with the stage's ``predict_voxels(batch)``
    (``[B, X, Y, Z]`` on ``info.grid``), computed under ``torch.no_grad()`` on the stage's device."""
    with torch.no_grad():
        pred = stage.predict_voxels(move_data_to_device(batch, stage.device))
    if tuple(pred.shape[1:]) != tuple(info.grid.shape):
        raise ValueError(f"predict_voxels returned {list(pred.shape)}, expected [B, "
                         f"{', '.join(map(str, info.grid.shape))}] on the dataset grid")
    return batch_figure(batch, pred.cpu(), info, 0, title, **options)
