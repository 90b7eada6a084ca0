# Settings shared by every dbfly console script; config.yaml, eval_app.yaml and train_app.yaml
# add the policy (and the model/training groups) on top.
defaults:
  - paths: default
  - data: procedural
  - benchmark: small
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
format: llamafactory  # export format
decimals: 4  # answer serialisation
stats:
  splits: present  # every split directory under data.root; or all, or a comma list (data.split on the command line wins)
preview:
  split: train
  episode: 0  # index in the split, or an episode id
  frames: 8  # frames along the expert path on the contact sheet
  size: 128

hydra:
  run:
    dir: ${paths.output_dir}/${hydra:job.name}/${command}/${now:%Y-%m-%d_%H-%M-%S}_${oc.select:job_name,${variant.name}}_seed${seed}
  sweep:
    dir: ${paths.output_dir}/multirun/${hydra:job.name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.num}_${oc.select:job_name,${variant.name}}_seed${seed}  # run dirs named after the job and seed
  job:
    chdir: false
bench:
  suites: [labelling, render, generate, rollout, model]
  model_dir: null  # model suite: a trained model directory (e.g. RUN/model); null: the tiny model, briefly trained
  gpu:  # gpu suite (not in the default list): Qwen3-VL-8B architecture, random weights, LoRA step + batched decision
    device: cuda
    dtype: bfloat16
    image_size: 448  # 196 visual tokens per image
    prompt_tokens: 360  # our full-variant prompt's text tokens under the Qwen tokenizer (about)
    answer_tokens: 160  # a four-decimal answer with digits as single tokens (about)
    decision_batch: 8
    activation_checkpointing: false
    text: {}  # overrides of the text config (e.g. a smaller model for a CPU check)
    vision: {}
  vision:  # vision suite (not in the default list): the tiny model learning to see a red square
    inits: [random, lowpass]
    seeds: [0, 1, 2]
    steps: 400
    eval_every: 100
    colours: [[200, 30, 30]]
    lrs: [3.0e-3, 1.0e-3]  # side by side: the tiny recipe's fine-tuning lr and the pretraining's
  serve:  # serve suite (not in the default list): dbfly-serve of the tiny model (random weights) on loopback
    clients: 8  # concurrent clients, against dynamic batching (max_batch = clients) and one request at a time
    requests_per_client: 4
    max_wait_ms: 50.0  # serve.max_wait_ms
    max_new_tokens: 256  # constrained decoding: full answers
    overhead_requests: 8  # per view size / encoding, one client
    threads: 1  # torch threads (the same for both modes)
