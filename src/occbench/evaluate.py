"""``python -m occbench.evaluate ckpt=PATH [split=val|test] [data=...] [+data_overrides.KEY=VALUE]``: evaluate
a checkpoint.

The run's resolved ``config.yaml`` (written by ``occbench.train`` beside ``checkpoints/``) says which
datamodule and stage produced the checkpoint; a ``data=...`` choice here replaces its dataset, and
``data_overrides`` changes single keys of whichever data config is used (e.g. ``+data_overrides.num_test=64``:
the same synthetic benchmark with 64 test samples).
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import lightning as L
from hydra.core.hydra_config import HydraConfig
from hydra.utils import get_class, instantiate
from omegaconf import DictConfig, OmegaConf

from occbench.errors import CheckpointError, ConfigError
from occbench.train import CONFIG_DIR, report_errors, scalars
from occbench.utils import atomic_write_json, config_hash
from occbench.utils.checkpoint import load_lightning_checkpoint
from occbench.utils.config import check_targets
from occbench.utils.knobs import check_knobs

log = logging.getLogger("occbench.evaluate")


def run_config(ckpt: Path) -> DictConfig:
    """The resolved config of the run that wrote ``ckpt`` (``<run>/checkpoints/x.ckpt`` → ``<run>/config.yaml``)."""
    path = ckpt.parent.parent / "config.yaml"
    if not path.is_file():
        raise CheckpointError(f"{ckpt}: no run config at {path}; was it written by occbench.train?")
    return OmegaConf.load(path)


def open_run(cfg: DictConfig) -> tuple[Path, DictConfig, DictConfig]:
    """``(checkpoint, its run's config, the data config to use)``, each checked before anything is built.

    The checkpoint is read weights-only first (a bad or unsafe file is one line), and every ``_target_`` of
    the run's ``config.yaml`` and of a ``data=`` override must be an allowed class
    (``occbench.utils.config.check_targets``): a run directory can come from someone else.
    """
    if OmegaConf.is_missing(cfg, "ckpt"):
        raise ConfigError("ckpt=PATH is required: a checkpoint written by occbench.train")
    ckpt = Path(cfg.ckpt)
    if not ckpt.is_file():
        raise CheckpointError(f"ckpt={str(ckpt)!r}: checkpoint file not found")
    load_lightning_checkpoint(ckpt, "ckpt", "a checkpoint written by occbench.train")
    run = run_config(ckpt)
    check_targets(run, str(ckpt.parent.parent / "config.yaml"))
    data = cfg.data if cfg.get("data") is not None else run.data
    if cfg.get("data_overrides"):
        data = OmegaConf.merge(data, cfg.data_overrides)
    check_targets({"data": data}, "data")
    check_knobs(OmegaConf.create({"data": data}), "the data config to evaluate on")
    return ckpt, run, data


def restore_stage(run: DictConfig, ckpt: Path, info) -> L.LightningModule:
    """The stage named by the run's config with its weights from ``ckpt`` (read weights-only: no code runs)."""
    return get_class(run.model._target_).load_from_checkpoint(ckpt, info=info, weights_only=True)


def evaluate(cfg: DictConfig, output_dir: str | Path) -> dict:
    if cfg.split not in ("val", "test"):
        raise ConfigError(f"split={cfg.split!r}: expected 'val' or 'test'")
    ckpt, run, data_cfg = open_run(cfg)
    L.seed_everything(run.seed, workers=True)
    datamodule = instantiate(data_cfg)
    model = restore_stage(run, ckpt, datamodule.info)
    trainer = L.Trainer(accelerator=run.trainer.get("accelerator", "auto"), devices=1, logger=False)
    if cfg.split == "val":
        trainer.validate(model, datamodule=datamodule)
    else:
        trainer.test(model, datamodule=datamodule)
    result = {"checkpoint": str(ckpt.resolve()), "run": str(ckpt.resolve().parent.parent),
              "run_config_hash": config_hash(run), "split": cfg.split, "exp_name": run.exp_name,
              "data": OmegaConf.to_container(data_cfg, resolve=True),
              "metrics": scalars(trainer.callback_metrics, cfg.split)}
    atomic_write_json(Path(output_dir) / "metrics.json", result)
    return result


@hydra.main(version_base="1.3", config_path=CONFIG_DIR, config_name="evaluate")
@report_errors
def main(cfg: DictConfig) -> None:
    evaluate(cfg, HydraConfig.get().runtime.output_dir)


if __name__ == "__main__":
    main()
