# Variant wo_smdc (DESIGN.md variants table)
name: wo_smdc
fields: [stop]
corridor: true
stop_label: convergence
stop_policy: model
sampling: true
