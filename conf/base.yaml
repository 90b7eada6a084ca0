# Settings shared by every dbfly console script. Each app's root adds only what it reads:
# config.yaml (dbfly-data: benchmark, export, stats, preview), bench_app.yaml (dbfly-bench),
# eval_app.yaml, train_app.yaml, serve_app.yaml, report_app.yaml.
defaults:
  - paths: default
  - data: procedural
  - deliberation: paper
  - variant: full
  - stop: null  # stop=threshold|detector|detector_3dg replaces the policy's stop flag
  - eval: default
  - sim: procedural  # after eval: sim=airsim sets eval.batch_size to its instances
  - _self_

seed: 42
threads: null  # torch intra-op threads per job (1 when jobs run in parallel on a small machine)
# resolution the procedural views are rendered at, in training and in closed loop alike: the
# VLM policy's model input size when policy=vlm (no resize in between), else data.image_size
render_size: ${oc.select:policy.render_size,${data.image_size}}
command: null  # set by the console script's first argument (e.g. `dbfly-data stats`)
decimals: 4  # answer serialisation

hydra:
  run:
    dir: ${paths.output_dir}/${hydra:job.name}/${command}/${now:%Y-%m-%d_%H-%M-%S}_${oc.select:job_name,${variant.name}}_seed${seed}
  sweep:
    dir: ${paths.output_dir}/multirun/${hydra:job.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}_${oc.select:job_name,${variant.name}}_seed${seed}  # run dirs named after the job and seed
  job:
    chdir: false
