# dbfly-bench: performance benchmarks (suites below; README "Benchmarks").
defaults:
  - base
  - _self_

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
    tasks: [colour]  # colour: "is the red car visible?" | binding: the question names 1 of 4 colours, a distractor square is always there
    # more, added with +: square=[lo,hi] (px, default 10-64), curriculum=[[lo,hi,steps],...] (other sizes first),
    # palette_name=world (binding over the simulator's 11 colours), background=render (object-free scene views),
    # size={patch_size:8}, image_size=256
  compile:  # compile suite (not in the default list): fine-tuning steps of the default recipe's architecture, eager vs compiled
    parts: [language_model, visual]  # which submodules torch.compile wraps
    dynamic: true  # the batches' sequence lengths vary by a few tokens
    steps: 30  # timed steps each, alternating eager and compiled
    warmup_steps: 10  # untimed for the speedup; their excess over eager is the compile cost
    batch_size: 8
  freeze:  # freeze suite (not in the default list): fine-tuning steps of the default recipe's architecture, every weight vs all but the vision tower
    steps: 30  # timed steps each, alternating the two copies
    warmup_steps: 5
    batch_size: 8
  batch:  # batch suite (not in the default list): fine-tuning steps of the default recipe's architecture per (batch size, threads)
    batch_sizes: [8, 16, 32]  # the first is the tiny recipe's (train.batch_size): the base of the ratios
    threads: [2]  # torch intra-op threads, e.g. [1, 2]
    steps: 12  # timed steps each, alternating the settings
    warmup_steps: 3
  serve:  # serve suite (not in the default list): dbfly-serve of the tiny model (random weights) on loopback
    clients: 8  # concurrent clients, against dynamic batching (max_batch = clients) and one request at a time
    requests_per_client: 4
    max_wait_ms: 50.0  # serve.max_wait_ms
    max_new_tokens: 256  # constrained decoding: full answers
    overhead_requests: 8  # per view size / encoding, one client
    threads: 1  # torch threads (the same for both modes)
