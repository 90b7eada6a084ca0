# The Lightning Trainer every trainer config starts from (cpu, gpu; ddp and fsdp extend gpu).
_target_: lightning.Trainer
accelerator: cpu
devices: 1
precision: 32-true
max_epochs: ${train.max_epochs}
accumulate_grad_batches: ${train.accumulate_grad_batches}
gradient_clip_val: 1.0
log_every_n_steps: 10
num_sanity_val_steps: 0
default_root_dir: ${paths.run_dir}
enable_progress_bar: true
deterministic: false
