# A policy served by dbfly-serve (policy.url=ws://HOST:PORT). The handshake must name this run's
# variant; views are rendered at the server model's input size (set policy.render_size to it).
name: remote
_target_: dbfly.policy.remote.RemotePolicy
_convert_: all  # the variant as a plain dict
url: ws://127.0.0.1:8765
variant: ${variant}  # checked against the server's (check_variant=false: skip)
check_variant: true
render_size: ${oc.select:model.image_size,${data.image_size}}  # must equal the server's image_size
timeout_s: 60.0  # per request; a timeout is a policy fault of every episode in the step (the run goes on)
connect_timeout_s: 10.0
wait_ready_s: 120.0  # at start: wait this long for a server still loading its model
retries: 5  # a lost connection or a "busy" reply: reconnect / resend after a backoff, this many times
backoff_s: 0.2  # doubled per retry, up to backoff_max_s (with jitter)
backoff_max_s: 5.0
image_encoding: raw  # raw | png | jpeg (jpeg is lossy: records then differ from a local run)
api_key_env: DBFLY_SERVE_API_KEY
api_key_file: null
max_message_mb: 8.0
