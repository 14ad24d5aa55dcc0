"""Lightning callbacks every run gets from ``occbench.train``."""

from __future__ import annotations

import lightning as L


class EpochSeed(L.Callback):
    """Reseed every training epoch from ``(seed, epoch)``.

    Random choices inside an epoch (reference points, noise levels, augmentation) then depend only on
    the epoch, so a run resumed from ``last.ckpt`` computes what the uninterrupted run would have.
    """

    def __init__(self, seed: int) -> None:
        self.seed = seed

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        L.seed_everything(self.seed * 1000 + trainer.current_epoch, workers=True, verbose=False)
