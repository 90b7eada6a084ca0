# @package _global_
# The released DBFly checkpoint (a merged Qwen3-VL-8B fine-tune) evaluated as the authors'
# eval_DBFly.py does: the cameras' 1024x1024 images handed to the processor unresized, fp16,
# free greedy decoding (256 new tokens), batch 1, the release label preset, and the B,G,R arrays
# AirSim sends passed on as they come. One override:
#   dbfly-eval model=dbfly_release model.path=<checkpoint> data=uav_vln_fov data.root=<dataset> sim=airsim
defaults:
  - override /policy: vlm
model:
  name: dbfly_release
  path: ???  # the released checkpoint directory (merged weights + processor)
  seed: 0
  image_size: null  # no resize: the processor sees the 1024x1024 views (its own smart resize only)
  dtype: fp16
  device: cuda
  finetune: lora  # only for training from it (LoRA r=8 / alpha=16 / dropout 0, as the paper)
  lora: {r: 8, alpha: 16, dropout: 0.0}
  decoding: free
deliberation:
  preset: release  # the corridor state of the prompt as the released loop computes it
render_size: 1024  # procedural views at the released cameras' resolution (AirSim: settings.json decides)
sim:
  color_order: bgr  # the arrays the policy gets: B,G,R, as the released loop passed AirSim's bytes
eval:
  batch_size: 1  # the released evaluation's batch
