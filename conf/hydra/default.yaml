# Run directories: outputs/<exp>/<time>/ for single runs, multirun/<time>/<job> for -m sweeps.
run:
  dir: ${paths.root_dir}/outputs/${exp_name}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.root_dir}/multirun/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}
job:
  chdir: false
