# Variant dg3vln_style (DESIGN.md variants table)
name: dg3vln_style
fields: [target_direction]
corridor: false
stop_label: null
stop_policy: detector
sampling: false
