# The VLM policy (a model directory, optionally with a LoRA adapter) with the variant's stop policy.
name: vlm
# free (as the released evaluation) | constrained (xgrammar, always parses); the model config may
# name its own default (model=tiny: constrained), policy.decoding=... overrides either
decoding: ${oc.select:model.decoding,free}
max_new_tokens: 256
adapter: null  # a saved LoRA adapter directory to apply on model.path
render_size: ${model.image_size}  # procedural views rendered at the model's input size
