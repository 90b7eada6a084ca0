# dbfly-serve: serve a policy (the VLM of model=..., + policy.adapter; or a baseline) over websockets.
defaults:
  - base
  - policy: vlm
  - train: null  # model=tiny names its training recipe; dbfly-serve reads none of it
  - model: tiny
  # the model's default recipe, as in dbfly-train (conf/recipe/<model>.yaml where it exists): a bare model=tiny
  # is the base that dbfly-train's default fine-tunes and its zero-shot row flies; recipe=plain the linear-patch one
  - optional recipe: ${model}
  - _self_

serve:
  host: 127.0.0.1  # another address is refused unless an API key is configured
  port: 8765  # 0: any free port (printed, and written to <run dir>/serve.json)
  api_key_env: DBFLY_SERVE_API_KEY  # the key (>= 16 characters) from this environment variable...
  api_key_file: null  # ...or from this file (mode 600); never from the command line
  max_batch: 8  # steps per batched forward
  max_wait_ms: 50.0  # how long the oldest request waits for others (only while other clients may still send)
  max_queue: 32  # steps waiting for a forward; a request beyond gets a "busy" reply
  max_connections: 64
  max_inflight_per_connection: 4
  max_message_mb: 8.0  # a frame over this closes its connection (1009 "message too big")
  max_items_per_request: 64
  max_image_side: 2048
  max_image_pixels: 4194304  # 2048 x 2048
  ping_interval_s: 20.0
  open_timeout_s: 10.0
