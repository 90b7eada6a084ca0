# @package _global_
# A tiny Qwen3-VL-architecture model built locally (random init, byte-level BPE tokenizer on the
# prompt/answer corpus), loaded with from_pretrained like a real checkpoint. It has no
# pretrained weights, so it is fully fine-tuned with a CPU-sized schedule.
model:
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
  decoding: constrained  # a minutes-old model from scratch emits invalid JSON often; free decoding: policy.decoding=free
  lora: {r: 8, alpha: 16, dropout: 0.0}
train:
  lr: 3.0e-3
  batch_size: 8
  accumulate_grad_batches: 1
  max_epochs: 3  # 3 passes over 8,000 samples (reports/benchmarks/issue4_model.md: the runs compared)
  max_train_samples: 8000
  num_workers: 0  # the views are prefetched and the text encodings cached: a loader worker would only compete for the 2 cores
  prefetch_workers: 2  # render every training view up front on both cores
  warmup_ratio: 0.05
  decision_weight: 5.0  # the 4 decision tokens weigh 5x the ~45 waypoint-number tokens: without it, most runs never learn to stop
