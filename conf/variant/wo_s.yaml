# Variant wo_s (DESIGN.md variants table)
name: wo_s
fields: [target_direction, diagnosis, action, stop]
corridor: true
stop_label: convergence
stop_policy: model
sampling: false
