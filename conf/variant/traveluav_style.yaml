# Variant traveluav_style (DESIGN.md variants table)
name: traveluav_style
fields: []
corridor: false
stop_label: null
stop_policy: detector
sampling: false
