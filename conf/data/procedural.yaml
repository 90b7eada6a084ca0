# The embedded procedural benchmark, written in the UAV-VLN-FOV layout.
name: procedural
root: ${paths.data_dir}/procedural_${oc.select:benchmark.name,small}  # dbfly-data generate benchmark=NAME writes here
split: train  # train | test | unobject | unscene | all (the three test splits)
meta_dir: null  # default <root>/meta
skip_invalid: false  # true: skip corrupt episodes, counted and reported
expect_train_episodes: null  # a job measured on one benchmark's train split names its size: any other is refused
# the rebalancing draw (paper section 5.1: seed 42), the held-out validation slice and any sample cap:
# fixed across training seeds, so a multi-seed study varies the training, not the data
sampling_seed: 42
image_size: 128  # lazily rendered front/down views
# each state's rendered views kept on disk, keyed by the scene file, the pose, the size and the simulator's code,
# so a study's jobs render a state once (dbfly.sim.render_store; ~29 KB a state); null: render every time
render_store: ${paths.cache_dir}/renders
# refuse (skip_invalid: count) a mark.json target farther than this from every spawn-area record;
# null: no limit. Why 50 m: DEFAULT_MAX_TARGET_MATCH_M in src/dbfly/data/spawnarea.py
max_target_match_m: 50.0
