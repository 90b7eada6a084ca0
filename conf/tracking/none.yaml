# No experiment tracking (run directories only).
enabled: false
uri: null
log_dir: ${paths.log_dir}
experiment: ${oc.select:study,dbfly}
recordings_max: 0
