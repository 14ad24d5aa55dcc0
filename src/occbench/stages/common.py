"""Pieces every stage shares: the optimiser and schedule from plain config values, the loss sum, and the
validation/test hooks."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import lightning as L
import torch

from occbench.errors import OccbenchError


def build_optimizer(params: Iterable[torch.nn.Parameter] | Iterable[Mapping], optim: Mapping,
                    steps_per_epoch: int) -> dict:
    """AdamW with linear warm-up then a step decay at epoch milestones, as both papers train.

    Args:
        params: trainable parameters, or parameter groups ``{"params": [...], "lr_mult": m}`` whose learning
            rate is ``m · optim["lr"]`` (e.g. the VisHall3D code's image backbone at lr/10); parameters that do
            not require gradients are left out, and so are groups left empty.
        optim: ``lr``, ``weight_decay``, ``warmup_iters`` (0 = none), ``milestones`` (epochs) and
            ``gamma`` (decay factor at each milestone).
        steps_per_epoch: optimiser steps per epoch, to place the milestones on a per-step schedule.

    Returns:
        What ``LightningModule.configure_optimizers`` returns, with a per-step scheduler.
    """
    lr = float(optim["lr"])
    items = list(params)
    if items and isinstance(items[0], Mapping):
        groups = [{"params": [p for p in g["params"] if p.requires_grad], "lr": lr * float(g.get("lr_mult", 1.0))}
                  for g in items]
        params = [g for g in groups if g["params"]]
    else:
        params = [p for p in items if p.requires_grad]
    if not params:
        raise ValueError("no trainable parameters: every module of this stage is frozen")
    optimizer = torch.optim.AdamW(params, lr=lr, weight_decay=float(optim["weight_decay"]))
    warmup = int(optim.get("warmup_iters", 0))
    milestones = [int(m) * max(steps_per_epoch, 1) for m in optim.get("milestones", [])]
    gamma = float(optim.get("gamma", 0.1))

    def factor(step: int) -> float:
        warm = min(1.0, (step + 1) / warmup) if warmup > 0 else 1.0
        return warm * gamma ** sum(step >= m for m in milestones)

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}


class EvaluatedStage(L.LightningModule):
    """A stage that evaluates its validation and test splits alike: Lightning's four evaluation hooks call
    ``_eval_step(batch, batch_idx, split)`` and ``_eval_epoch_end(split)`` with ``split`` ``"val"`` or
    ``"test"``."""

    def _eval_step(self, batch: Mapping, batch_idx: int, split: str) -> None:
        raise NotImplementedError

    def _eval_epoch_end(self, split: str) -> None:
        raise NotImplementedError

    def validation_step(self, batch: Mapping, batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "val")

    def on_validation_epoch_end(self) -> None:
        self._eval_epoch_end("val")

    def test_step(self, batch: Mapping, batch_idx: int) -> None:
        self._eval_step(batch, batch_idx, "test")

    def on_test_epoch_end(self) -> None:
        self._eval_epoch_end("test")


class NonFiniteLossError(OccbenchError):
    """A loss term became NaN or infinite."""


def total_loss(module: L.LightningModule, terms: Mapping[str, torch.Tensor], batch: Mapping,
               batch_idx: int) -> torch.Tensor | None:
    """Sum the loss terms of a training step, refusing non-finite ones.

    With ``module.on_nonfinite == "stop"`` (the default; ``trainer.on_nonfinite`` in the config) a
    non-finite term stops the run with an error naming the term and the batch; with ``"skip"`` the
    step returns ``None``, which makes Lightning skip backward and the optimiser step, and the number of
    skipped batches is logged as ``train/skipped_batches``.
    """
    bad = [name for name, value in terms.items() if not torch.isfinite(value).all()]
    if not bad:
        return sum(terms.values())
    frames = [f"{m.get('sequence', '?')}/{m.get('frame_id', '?')}" for m in batch.get("meta", [])]
    where = f"epoch {module.current_epoch}, batch {batch_idx}" + (f" (frames {', '.join(frames)})" if frames else "")
    if getattr(module, "on_nonfinite", "stop") != "skip":
        values = ", ".join(f"{name}={terms[name].detach().float().mean().item()}" for name in bad)
        raise NonFiniteLossError(f"non-finite loss term {values} at {where}; "
                                 "set trainer.on_nonfinite=skip to skip such batches")
    module.skipped_batches = getattr(module, "skipped_batches", 0) + 1
    module.log("train/skipped_batches", float(module.skipped_batches), reduce_fx="max")
    return None
