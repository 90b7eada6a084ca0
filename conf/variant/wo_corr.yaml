# Variant wo_corr (DESIGN.md variants table)
name: wo_corr
fields: [target_direction, diagnosis, action, stop]
corridor: false
stop_label: convergence
stop_policy: model
sampling: true
