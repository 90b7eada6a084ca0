# MLflow tracking: a local SQLite database by default (MLflow 3 refuses the ./mlruns file store),
# or any tracking server through tracking.uri. One run per job; one parent run per multirun sweep.
enabled: true
uri: null  # null: sqlite:///${paths.log_dir}/mlflow.db (artifacts beside it in mlartifacts/)
log_dir: ${paths.log_dir}
experiment: ${oc.select:study,dbfly}
recordings_max: 5  # .rrd files per split logged as artifacts
