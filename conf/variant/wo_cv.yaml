# Variant wo_cv (DESIGN.md variants table)
name: wo_cv
fields: []
corridor: false
stop_label: null
stop_policy: threshold
sampling: true
