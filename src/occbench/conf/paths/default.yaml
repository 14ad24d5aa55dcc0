root_dir: ${oc.env:OCCBENCH_ROOT,.}
output_dir: ${hydra:runtime.output_dir}
cache_dir: ${oc.env:OCCBENCH_CACHE,${paths.root_dir}/.cache}
data_dir: ${paths.root_dir}/data
