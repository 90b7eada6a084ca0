# The paper's split sizes (2,228 / 152 / 164 / 173 trajectories).
name: paper
seed: 0
splits: {train: 2228, test: 152, unobject: 164, unscene: 173}
scenes_per_style: 4  # 12 seen scenes + 4 unseen, close to the 14 of UAV-VLN-FOV
unseen_style: waterfront
unseen_categories: [horse, tent, bus, bench]
prior_shares: {front: 0.68, down: 0.13, front_right: 0.11, front_left: 0.08}
start_distance: [20.0, 90.0]  # m from the target
start_altitude: [5.0, 40.0]  # m above ground
distractors: [2, 4]
image_size: 128
workers: 2  # processes for generation
write_log: true  # also write log/%06d.json per frame, as the real layout has
