# @package _global_
# The default recipe (recipe=grounded_dagger, as job=full_conv_dense_grounded_dagger) fine-tuned from a base
# pretrained on 4x the worlds (480 instead of 120, each seen twice as before: 4x the pretraining steps, its own
# hash, built once). Issue 12, item 1: the base stands in for a VLM's pretraining, which is where Qwen3-VL
# learns to find a named object; every fine-tuning job reads it, so its compute is spent once, not per job.
# Hypothesis, written before the run (thirteenth session): the default base grounds barely above the majority
# answer on held-out worlds (exact match 35.6 %; "where" 24 % against a 26 % majority, "direction" 52 % against
# 36 %), and its training loss was still falling when it stopped, while the vision probe showed that 40 worlds
# are memorised rather than grounded. Four times the worlds and steps should lift held-out grounding clearly
# (exact match > 40 %, "direction" > 60 %); if the fine-tune is limited by what the base sees, Test SR and the
# direction read from the views where the prior is wrong rise with it (+3-6 pp overall over 3 seeds). If SR
# does not move while grounding does, the fine-tune, not the base, is what limits the embedded learner.
defaults:
  - full_conv_dense_grounded_dagger
model:
  pretrain:
    worlds: 480
job_name: full_pretrain_x4
