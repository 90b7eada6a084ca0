# @package _global_
# The default recipe (recipe=grounded_dagger, as job=full_conv_dense_grounded_dagger) with the vision tower
# frozen in fine-tuning (model.freeze_vision; issue 12). The paper's LoRA leaves Qwen3-VL's vision tower as
# pretrained, so this is also the more faithful stand-in. The dense grounding term trains the tower's own
# tokens, so it goes (dbfly-train refuses it with a frozen tower); the target term stays.
# Hypothesis, written before the run: a step is ~1.35x faster (148 -> 109 ms measured side by side, batch 8:
# the tower's backward is skipped), so a job is ~3-4 min shorter at the same steps. SR stays within a few pp
# of the default: the target term, which carried most of the grounding gain (+4.0 pp of +6.0), still makes the
# prompt's last position read the base's tokens; what the dense term added (unresolved, on Test US) may go.
defaults:
  - full_conv_dense_grounded_dagger
model:
  freeze_vision: true
train:
  grounding:
    dense_weight: 0.0
    target_weight: 1.0
job_name: full_frozen_vision
