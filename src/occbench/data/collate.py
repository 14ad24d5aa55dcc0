"""Batch collation of data-contract samples (``docs/data_contract.md``)."""

from __future__ import annotations

from collections.abc import Mapping

import torch


def collate(samples: list[Mapping]) -> dict:
    """Stack samples into a batch: tensors gain a leading ``B``; ``meta`` (and any non-tensor value) becomes
    a list of length ``B``.

    Args:
        samples: dicts with the same keys and, per tensor key, the same shape.

    Returns:
        The batch dict.
    """
    if not samples:
        raise ValueError("collate got an empty list of samples")
    keys = list(samples[0])
    for i, sample in enumerate(samples[1:], start=1):
        if set(sample) != set(keys):
            diff = sorted(set(sample) ^ set(keys))
            raise ValueError(f"sample {i} has keys differing from sample 0 in {diff}")
    batch = {}
    for key in keys:
        values = [sample[key] for sample in samples]
        if key != "meta" and all(isinstance(v, torch.Tensor) for v in values):
            shapes = {tuple(v.shape) for v in values}
            if len(shapes) > 1:
                raise ValueError(f"cannot stack key {key!r}: shapes differ across samples {sorted(shapes)}")
            batch[key] = torch.stack(values)
        else:
            batch[key] = values
    return batch
