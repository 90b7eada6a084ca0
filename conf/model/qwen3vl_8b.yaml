# Qwen3-VL-8B from a local checkpoint directory (the paper's base model).
name: qwen3vl_8b
path: ???  # model.path=/path/to/Qwen3-VL-8B-Instruct
seed: 0
image_size: 448  # multiple of 32: (448/32)^2 = 196 visual tokens per image
dtype: bf16
device: cuda
finetune: lora  # rank 8 / alpha 16 / dropout 0 (paper, LLaMA-Factory defaults)
lora: {r: 8, alpha: 16, dropout: 0.0}
