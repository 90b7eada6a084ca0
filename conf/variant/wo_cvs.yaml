# Variant wo_cvs (DESIGN.md variants table)
name: wo_cvs
fields: []
corridor: false
stop_label: null
stop_policy: threshold
sampling: false
