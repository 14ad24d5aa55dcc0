# `python -m occbench.prepare data=<dataset> data.root=PATH [downsample=[2,4]] [splits=[train,val]]`: check a
# real dataset's tree, build the split indexes, write downsampled labels and the class counts (src/occbench/prepare.py).
defaults:
  - data: null              # required: semantickitti | kitti360 | occ3d_nuscenes
  - override hydra/job_logging: stdout
  - override hydra/hydra_logging: none
  - _self_

downsample: null            # label factors to write, e.g. [2,4]; null: the data config's label_scale when > 1
splits: null                # splits to check and index, e.g. [train,val]; null: train, val and data.test_on

hydra:
  help:
    app_name: occbench.prepare
    header: |
      occbench.prepare: Check a real dataset's tree, build the split indexes, write downsampled labels and the class counts:
      data=semantickitti|kitti360|occ3d_nuscenes data.root=PATH.
    footer: Each key is explained in conf/prepare.yaml.
    template: |
      ${hydra.help.header}
      == Keys (key=value) ==
      $CONFIG
      ${hydra.help.footer}
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false
