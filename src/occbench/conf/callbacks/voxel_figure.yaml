# The qualitative figure of one fixed sample (occbench.callbacks.VoxelFigure): logged to TensorBoard as
# val/voxels at each validation, written to <run>/figures/test_sample.png after testing (the report shows it).
# `callbacks.voxel_figure.enabled=false` turns it off; it changes no number of the run (not hashed).
voxel_figure:
  _target_: occbench.callbacks.VoxelFigure
  enabled: true
  val_index: 0              # validation sample of the TensorBoard figure
  test_index: 0             # test sample of figures/test_sample.png
  dirpath: ${paths.output_dir}/figures
  render_width: 320         # pixels per 3-D render (its height follows from the grid)
