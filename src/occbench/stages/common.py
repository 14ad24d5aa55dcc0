"""Pieces every stage shares: optimiser and schedule construction from plain config values."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import torch


def build_optimizer(params: Iterable[torch.nn.Parameter], optim: Mapping, steps_per_epoch: int) -> dict:
    """AdamW with linear warm-up then a step decay at epoch milestones, as both papers train.

    Args:
        params: trainable parameters.
        optim: ``lr``, ``weight_decay``, ``warmup_iters`` (0 = none), ``milestones`` (epochs) and
            ``gamma`` (decay factor at each milestone).
        steps_per_epoch: optimiser steps per epoch, to place the milestones on a per-step schedule.

    Returns:
        What ``LightningModule.configure_optimizers`` returns, with a per-step scheduler.
    """
    params = [p for p in params if p.requires_grad]
    if not params:
        raise ValueError("no trainable parameters: every module of this stage is frozen")
    optimizer = torch.optim.AdamW(params, lr=float(optim["lr"]), weight_decay=float(optim["weight_decay"]))
    warmup = int(optim.get("warmup_iters", 0))
    milestones = [int(m) * max(steps_per_epoch, 1) for m in optim.get("milestones", [])]
    gamma = float(optim.get("gamma", 0.1))

    def factor(step: int) -> float:
        warm = min(1.0, (step + 1) / warmup) if warmup > 0 else 1.0
        return warm * gamma ** sum(step >= m for m in milestones)

    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}
