# A VLM behind an OpenAI-compatible chat server (vLLM, SGLang): policy.base_url=http://HOST:PORT/v1
# policy.model=<served model or LoRA adapter name>. Same prompts and parser as policy=vlm.
name: openai
_target_: dbfly.policy.openai_compat.OpenAIPolicy
_convert_: all  # plain dicts and lists for variant and extra_body
base_url: http://127.0.0.1:8000/v1
model: ???  # the served name: vLLM --lora-modules NAME=..., or the base model's --served-model-name
variant: ${variant}
image_size: ${oc.select:model.image_size,null}  # views resized to the model's training input size (model=qwen3vl_8b: 448)
render_size: ${oc.select:model.image_size,${data.image_size}}
max_tokens: 256  # the released limit
guided: json_schema  # response_format with the answer's JSON schema | none (free decoding, as released)
concurrency: 8  # requests in flight for one decision step
retries: 3  # the openai client's own retries (backoff) before a counted request_failed fallback
timeout_s: 120.0
api_key_env: OPENAI_API_KEY  # read from the environment (vLLM --api-key / SGLang --api-key)
image_format: png  # lossless: the server sees the rendered pixels
extra_body: {}  # server-specific fields (e.g. SGLang {lora_path: NAME})
