# A tiny Qwen3-VL-architecture model built locally (byte-level BPE tokenizer on the prompt/answer
# corpus), pretrained on grounding / VQA renders (model.pretrain), loaded with from_pretrained like
# a real checkpoint, and fully fine-tuned with a CPU-sized schedule (train=tiny).
defaults:
  - override /train@_global_.train: tiny  # its CPU-sized recipe (conf/train/tiny.yaml)
  - _self_

name: tiny
path: null  # null: build once into ${paths.cache_dir}/tiny-qwen3vl-<hash>
seed: 0
image_size: 128  # (128/32)^2 = 16 visual tokens per image (64: 4; the target is a few pixels at 64)
size:  # overrides of dbfly.model.tiny.TINY_DEFAULTS
  hidden_size: 128
  intermediate_size: 384
  head_dim: 32
  mrope_section: [8, 4, 4]
  vision_hidden_size: 64
  vision_intermediate_size: 128
dtype: float32
device: cpu
finetune: full
freeze_vision: null  # null: the mode's own (full: trained; lora: frozen, as the paper); true: train all but the vision tower
decoding: constrained  # a minutes-old model from scratch emits invalid JSON often; free decoding: policy.decoding=free
lora: {r: 8, alpha: 16, dropout: 0.0}
# The pretraining stage that stands in for a VLM's (dbfly.model.pretrain): grounding / VQA on
# renders of worlds from a seed space disjoint from every benchmark scene, built once into
# the cache (hash of these settings) and loaded with from_pretrained. enabled=false: random init.
pretrain:
  enabled: true
  seed: 0
  vocabulary: open  # open: every category and style (incl. the benchmark's unseen ones, never its scenes) | closed
  unseen_categories: [horse, tent, bus, bench]  # left out when closed (the benchmarks' unseen ones, conf/benchmark)
  unseen_style: waterfront
  worlds: 120
  poses_per_world: 40
  questions_per_view: 3
  heldout_worlds: 12
  heldout_questions: 360
  epochs: 2
  batch_size: 16
  lr: 1.0e-3  # at 3e-3 the vision pathway rarely learns local colour (vision probe: 3 of 3 seeds at 1e-3 with lowpass, 1 of 3 at 3e-3)
  warmup_ratio: 0.05
  weight_decay: 0.0
  workers: 2
  pose_max_distance: 95.0  # m: poses drawn up to this far from their object (the benchmark starts 20-90 m away)
  curriculum: []  # stages before the main one, e.g. [{pose_max_distance: 25, epochs: 1}]: objects near first
  dense_weight: 0.0  # > 0: a dense grounding loss (each visual token's object category and colour, from the render masks)
