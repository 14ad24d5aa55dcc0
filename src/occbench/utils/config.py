"""Config helpers: the resolved plain-dict form of a run's config and a stable hash of it."""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Iterable

from omegaconf import DictConfig, OmegaConf

# Keys that say where or how a run executes, not what it computes: they do not change its result.
RUN_ONLY_KEYS = ("paths", "hydra", "resume", "ckpt_path", "logger", "callbacks", "data.cache_dir",
                 "data.num_workers", "data.root")


def resolved_container(cfg: DictConfig) -> dict:
    """The config with every interpolation resolved, as plain Python containers."""
    return OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)  # type: ignore[return-value]


def config_hash(cfg: DictConfig | dict, exclude: Iterable[str] = RUN_ONLY_KEYS, length: int = 12) -> str:
    """A short hash of what a run computes: the resolved config without the run-only keys."""
    if isinstance(cfg, DictConfig):
        raw = OmegaConf.to_container(cfg, resolve=False)
        raw.pop("hydra", None)
        # The run directory is decided after hashing; a constant stands in so the rest resolves.
        if "output_dir" in raw.get("paths", {}):
            raw["paths"]["output_dir"] = "<run>"
        container = resolved_container(OmegaConf.create(raw))
    else:
        container = copy.deepcopy(dict(cfg))
    for key in exclude:
        *parents, leaf = key.split(".")
        node = container
        for parent in parents:
            node = node.get(parent) if isinstance(node, dict) else None
        if isinstance(node, dict):
            node.pop(leaf, None)
    blob = json.dumps(container, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:length]
