# The real UAV-VLN-FOV dataset on disk (PROTOCOL.md section 5): images are the stored PNGs.
name: uav_vln_fov
root: ${paths.data_dir}/UAV-VLN-FOV
split: train
meta_dir: null
skip_invalid: false
image_size: null  # keep the stored resolution
