# Variant full (DESIGN.md variants table)
name: full
fields: [target_direction, diagnosis, action, stop]
corridor: true
stop_label: convergence
stop_policy: model
sampling: true
