"""occbench's Hydra plugins: the ``ablation`` sweeper (``ablation_sweeper.py``)."""
