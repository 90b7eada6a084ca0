# dbfly-report: tables and plots of a sweep.
defaults:
  - base
  - tracking: mlflow
  - _self_

report:
  sweep_dir: null  # a multirun directory (its job subdirectories hold config.json + metrics.json)
  parent_run: null  # or the sweep's MLflow parent run id
  studies: null  # default: every paper table whose rows the sweep covers
  out_dir: ${paths.root_dir}/reports
  name: null  # subdirectory for the sweep-level plots (default: sweep)
  label_stats: null  # a label_stats.json (dbfly-data stats) for the label-distribution plot
  compare_to: full  # each row's SR against this row's, paired by seed (<study>/contrasts.md); null: none
  n_boot: 2000  # bootstrap resamples of those paired intervals
