"""``python -m occbench.data.synthetic preview [rig=mono|surround] [out=DIR] [split=train] [index=0] ...``
writes PNGs of one sample; ``python -m occbench.data.synthetic timing [rig=mono|surround|both] [n=5]``
prints generation and cached-load times on one thread.

Other ``key=value`` arguments are ``SyntheticConfig`` fields (``image_size=96,320 voxel_size=0.8 ...``);
by default the smoke scale is used.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

from occbench.data.synthetic.datamodule import SyntheticDataset
from occbench.data.synthetic.generator import SyntheticConfig, generate_sample, single_thread

SMOKE = {"mono": {"image_size": (96, 320), "voxel_size": 0.8, "lidar_azimuths": 512},
         "surround": {"image_size": (64, 112), "voxel_size": 1.6, "lidar_azimuths": 512}}  # conf/scale/data/smoke.yaml
_INT_FIELDS = {"seed", "teacher_dim", "lidar_beams", "lidar_azimuths", "supersample"}
_FLOAT_FIELDS = {"voxel_size", "max_depth", "frame_dt"}


def _parse(args: list[str]) -> dict[str, str]:
    out = {}
    for arg in args:
        if "=" not in arg:
            raise SystemExit(f"expected key=value arguments, got {arg!r}\n{__doc__}")
        key, value = arg.split("=", 1)
        out[key] = value
    return out


def _config(rig: str, options: dict[str, str]) -> SyntheticConfig:
    fields = dict(SMOKE[rig])
    for key, value in options.items():
        if key == "image_size":
            fields[key] = tuple(int(v) for v in value.split(","))
        elif key in _INT_FIELDS:
            fields[key] = int(value)
        elif key in _FLOAT_FIELDS:
            fields[key] = float(value)
        elif key == "dynamic":
            fields[key] = value.lower() in ("1", "true", "yes")
        elif key == "depth_noise":
            fields[key] = value
        else:
            raise SystemExit(f"unknown option {key!r}\n{__doc__}")
    return SyntheticConfig(rig=rig, **fields)


def _depth_colors(depth: torch.Tensor, max_depth: float = 60.0) -> torch.Tensor:
    import matplotlib

    colored = torch.tensor(matplotlib.colormaps["turbo"]((1 - (depth / max_depth).clamp(0, 1)).numpy())[..., :3])
    return torch.where((depth > 0)[..., None], colored.float(), torch.zeros(3))


def preview(config: SyntheticConfig, split: str, index: int, out: Path) -> list[Path]:
    """Write the preview PNGs of one sample into ``out``; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sample, extra = generate_sample(config, split, index, extras=True)
    table = config.table
    colors = torch.tensor(table.colors, dtype=torch.float32) / 255
    rig = extra["rig"]
    views = rig.num_cameras
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name: str) -> None:
        path = out / name
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(path)

    def image_grid(rows: list[tuple[str, torch.Tensor]], name: str) -> None:
        """rows of (title, [V, H, W, 3]) images, one column per camera."""
        fig, axes = plt.subplots(len(rows), views, figsize=(3.2 * views if views > 1 else 10, 1.2 * len(rows) *
                                                            (3.2 if views > 1 else 10) * rig.image_size[0] /
                                                            rig.image_size[1] + 0.3 * len(rows)), squeeze=False)
        for r, (title, images) in enumerate(rows):
            for v in range(views):
                ax = axes[r][v]
                ax.imshow(images[v].clamp(0, 1).numpy())
                ax.set_xticks([])
                ax.set_yticks([])
                if v == 0:
                    ax.set_ylabel(title, fontsize=8)
                if r == 0:
                    ax.set_title(rig.camera_names[v], fontsize=8)
        save(fig, name)

    def rgb(key: str) -> torch.Tensor:
        return sample[key].permute(0, 2, 3, 1)

    image_grid([("t-1", rgb("img_prev")), ("t", rgb("img")), ("t+1", rgb("img_next"))], "rgb.png")
    pixel_class = extra["pixel_class"]
    semantics = torch.where((pixel_class >= 0)[..., None], colors[pixel_class.clamp(min=0)], torch.ones(3))
    lidar = sample["lidar_depth"]
    overlay = torch.where((lidar > 0)[..., None], _depth_colors(lidar), rgb("img") * 0.6)
    image_grid([("GT depth", _depth_colors(extra["gt_depth"][1])), (f"depth ({config.depth_noise})",
                _depth_colors(sample["depth"])), ("semantics", semantics), ("LiDAR", overlay)], "depth_semantics.png")
    if "teacher_feat" in sample:
        feat = sample["teacher_feat"].permute(0, 2, 3, 1)
        flat = feat.reshape(-1, feat.shape[-1])
        flat = flat - flat.mean(0)
        _, _, vectors = torch.pca_lowrank(flat, q=3, center=False)
        proj = flat @ vectors
        proj = (proj - proj.amin(0)) / (proj.amax(0) - proj.amin(0)).clamp(min=1e-6)
        image_grid([("teacher PCA", proj.reshape(*feat.shape[:3], 3))], "teacher.png")

    # Bird's-eye views: top-most labelled class per column, visibility and camera mask at the ground + 1 layer.
    label = sample["voxel_label"]
    empty = table.free_index if table.free_index is not None else table.empty_index
    occupied = (label != empty) & (label != table.ignore_index)
    z_index = torch.arange(label.shape[2]).expand_as(label)
    top = torch.where(occupied, z_index, -1).amax(2)
    top_label = label.gather(2, top.clamp(min=0)[..., None])[..., 0]
    bev = torch.where((top >= 0)[..., None], colors[top_label.clamp(max=len(colors) - 1)], torch.ones(3))
    vis = sample["visibility"]
    vis_colors = torch.tensor([[0.2, 0.8, 0.2], [0.9, 0.3, 0.2], [0.5, 0.5, 0.5]])
    ground_layer = torch.where(occupied, z_index, label.shape[2]).amin(2).clamp(max=label.shape[2] - 1)
    vis_layer = vis.gather(2, ground_layer[..., None])[..., 0].long()
    mask_frac = sample["camera_mask"].float().mean(2)
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6))
    for ax, (title, image) in zip(axes, [("labels (top view)", bev), ("visibility of the lowest occupied voxel",
                                                                     vis_colors[vis_layer]),
                                         ("camera mask (fraction of column)", mask_frac)], strict=True):
        # Grid x (forward) points up, y (left) points left.
        shown = image.flip(0).flip(1)
        ax.imshow(shown.numpy(), cmap="viridis" if shown.dim() == 2 else None, vmin=0, vmax=1)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    save(fig, "bev.png")

    # Legend of the classes present.
    present = sorted(set(label.unique().tolist()) - {table.ignore_index, empty})
    fig, ax = plt.subplots(figsize=(3, 0.25 * len(present) + 0.3))
    for i, c in enumerate(present):
        ax.add_patch(plt.Rectangle((0, i), 0.8, 0.8, color=colors[c].numpy()))
        ax.text(1.0, i + 0.4, table.names[c], va="center", fontsize=8)
    ax.set_xlim(0, 5)
    ax.set_ylim(0, max(len(present), 1))
    ax.axis("off")
    save(fig, "legend.png")
    return written


def timing(config: SyntheticConfig, n: int) -> dict[str, float]:
    """Median seconds per sample of generation (one thread, includes writing the cache) and cached load, as
    wall-clock and as this process's CPU time (the two differ when other processes share the cores)."""
    times: dict[str, list[float]] = {"generate": [], "generate_cpu": [], "load": [], "load_cpu": []}
    with tempfile.TemporaryDirectory() as tmp, single_thread():
        dataset = SyntheticDataset(config, "train", n, tmp)
        generate_sample(config, "train", n)  # warm-up (allocator, lazy imports)
        for phase in ("generate", "load"):
            for i in range(n):
                wall, cpu = time.perf_counter(), time.process_time()
                dataset[i]
                times[phase].append(time.perf_counter() - wall)
                times[f"{phase}_cpu"].append(time.process_time() - cpu)
    return {key: statistics.median(values) for key, values in times.items()}


def main(argv: list[str]) -> None:
    if not argv or argv[0] not in ("preview", "timing"):
        raise SystemExit(__doc__)
    options = _parse(argv[1:])
    if argv[0] == "preview":
        rig = options.pop("rig", "mono")
        out = Path(options.pop("out", f"synthetic_preview_{rig}"))
        split = options.pop("split", "train")
        index = int(options.pop("index", "0"))
        for path in preview(_config(rig, options), split, index, out):
            print(path)
        return
    rig = options.pop("rig", "both")
    n = int(options.pop("n", "5"))
    for name in ("mono", "surround") if rig == "both" else (rig,):
        config = _config(name, options)
        result = timing(config, n)
        cameras = 6 if name == "surround" else 1
        print(f"{name:9s} {cameras} x {config.image_size[0]}x{config.image_size[1]}, {config.voxel_size} m voxels: "
              f"generate {result['generate'] * 1e3:.1f} ms (CPU {result['generate_cpu'] * 1e3:.1f} ms) per sample "
              f"of 3 frames on one thread; cached load {result['load'] * 1e3:.2f} ms "
              f"(CPU {result['load_cpu'] * 1e3:.2f} ms)")


if __name__ == "__main__":
    main(sys.argv[1:])
