# The real UAV-VLN-FOV dataset on disk (PROTOCOL.md section 5): images are the stored PNGs.
name: uav_vln_fov
root: ${paths.data_dir}/UAV-VLN-FOV
split: train  # train | test | unobject | unscene | all (the three test splits), or a comma list
meta_dir: null
skip_invalid: false
expect_train_episodes: null  # a job measured on one benchmark's train split names its size: any other is refused
# the rebalancing draw (paper section 5.1: seed 42), the held-out validation slice and any sample cap:
# fixed across training seeds, so a multi-seed study varies the training, not the data
sampling_seed: 42
image_size: null  # keep the stored resolution
# refuse (skip_invalid: count) a mark.json target farther than this from every spawn-area record;
# null: no limit. Why 50 m: DEFAULT_MAX_TARGET_MATCH_M in src/dbfly/data/spawnarea.py
max_target_match_m: 50.0
