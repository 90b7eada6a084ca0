# Parallel local jobs (hydra-joblib-launcher): `hydra/launcher=local_parallel`.
# Each job should then use fewer threads (e.g. OMP_NUM_THREADS=1 on a 2-core laptop).
defaults:
  - joblib
n_jobs: 2
