# @package _global_
# A tiny Qwen3-VL-architecture model built locally (random init, byte-level BPE tokenizer on the
# prompt/answer corpus), loaded with from_pretrained like a real checkpoint. It has no
# pretrained weights, so it is fully fine-tuned with a CPU-sized schedule.
model:
  name: tiny
  path: null  # null: build once into ${paths.cache_dir}/tiny-qwen3vl-<hash>
  seed: 0
  image_size: 64  # (64/32)^2 = 4 visual tokens per image
  dtype: float32
  device: cpu
  finetune: full
  lora: {r: 8, alpha: 16, dropout: 0.0}
train:
  lr: 2.0e-3
  batch_size: 8
  accumulate_grad_batches: 1
  max_epochs: 1
  max_train_samples: 4000
  warmup_ratio: 0.05
