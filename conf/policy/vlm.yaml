# The VLM policy (a model directory, optionally with a LoRA adapter) with the variant's stop policy.
name: vlm
decoding: free  # free (as the released evaluation) | constrained (xgrammar, always parses)
max_new_tokens: 256
adapter: null  # a saved LoRA adapter directory to apply on model.path
render_size: ${model.image_size}  # procedural views rendered at the model's input size
