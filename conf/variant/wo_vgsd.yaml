# Variant wo_vgsd (DESIGN.md variants table)
name: wo_vgsd
fields: []
corridor: true
stop_label: null
stop_policy: threshold
sampling: true
