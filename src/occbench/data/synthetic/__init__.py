"""The synthetic benchmark: procedural street scenes with complete ground truth (``docs/synthetic.md``)."""

from occbench.data.synthetic.datamodule import SyntheticDataModule, SyntheticDataset, sample_keys
from occbench.data.synthetic.generator import SyntheticConfig, generate_labels, generate_sample

__all__ = ["SyntheticConfig", "SyntheticDataModule", "SyntheticDataset", "generate_labels", "generate_sample",
           "sample_keys"]
