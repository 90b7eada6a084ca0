# Every path a job reads or writes comes from here or from Hydra's output dir (never the cwd).
root_dir: ${oc.env:DBFLY_ROOT,${hydra:runtime.cwd}}
data_dir: ${paths.root_dir}/data
output_dir: ${paths.root_dir}/outputs
log_dir: ${paths.output_dir}/logs
cache_dir: ${paths.root_dir}/.cache/dbfly  # locally built models (tiny)
run_dir: ${hydra:runtime.output_dir}
