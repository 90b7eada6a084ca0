# Qwen2.5-VL-7B from a local checkpoint directory (the paper's zero-shot baseline).
name: qwen25vl_7b
path: ???  # model.path=/path/to/Qwen2.5-VL-7B-Instruct
seed: 0
image_size: 448  # multiple of 32: (448/28)^2 = 256 for patch 14 visual tokens per image
dtype: bf16
device: cuda
finetune: lora  # rank 8 / alpha 16 / dropout 0 (paper, LLaMA-Factory defaults)
lora: {r: 8, alpha: 16, dropout: 0.0}
