# The embedded procedural benchmark, written in the UAV-VLN-FOV layout.
name: procedural
root: ${paths.data_dir}/procedural_${benchmark.name}
split: train  # train | test | unobject | unscene | all (the three test splits)
meta_dir: null  # default <root>/meta
skip_invalid: false  # true: skip corrupt episodes, counted and reported
image_size: 128  # lazily rendered front/down views
