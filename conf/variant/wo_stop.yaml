# Variant wo_stop (DESIGN.md variants table)
name: wo_stop
fields: [target_direction, diagnosis, action, stop]
corridor: true
stop_label: proximity
stop_policy: model
sampling: true
