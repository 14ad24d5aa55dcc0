# `python -m occbench.export ckpt=PATH [data=NAME data.root=...] [split=test] [out=DIR]`: the predictions of a
# checkpoint in the official submission formats (src/occbench/export.py). Other keys as in conf/evaluate.yaml.
defaults:
  - evaluate
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: none
  - _self_

out: null                   # null: <run>/export/<dataset>_<split>

hydra:
  help:
    app_name: occbench.export
    header: |
      occbench.export: Write the predictions of a checkpoint (ckpt=PATH, written by occbench.train) in the official submission
      formats of a real dataset (SemanticKITTI / KITTI-360 .label files, Occ3D-nuScenes .npz).
    footer: Each key is explained in conf/export.yaml.
    template: |
      ${hydra.help.header}
      == Keys (key=value) ==
      $CONFIG
      ${hydra.help.footer}
  run:
    dir: .
  output_subdir: null
