# The paper's recipe (section 5.1): 2 epochs, batch 1, 16 accumulation steps, lr 1e-4,
# warmup ratio 0.1, cosine decay, AdamW.
lr: 1.0e-4
weight_decay: 0.0
warmup_ratio: 0.1
batch_size: 1
accumulate_grad_batches: 16
max_epochs: 2
val_fraction: 0.0  # the paper trains on every train trajectory (2,228): no validation; > 0 holds that share of whole episodes out
max_train_samples: null  # cap (counted in the run's report) for CPU-sized runs
max_val_samples: 64
num_workers: 0
prefetch_workers: 0  # >0: load every training view into memory up front with that many processes (CPU-sized runs)
activation_checkpointing: false
grounding:  # auxiliary grounding terms beside eq. 13 (not the paper's recipe; dbfly.model.finetune_grounding); 0: off
  dense_weight: 0.0  # each visual token's (category, colour) of the named object on it, on the train scenes' views
  target_weight: 0.0  # at the prompt's last position, which visual token shows the instruction's target (or none)
decision_weight: 1.0  # weight of the answer's decision tokens (before the waypoints) in the loss; 1 = eq. 13's plain mean
prior_dropout: 0.0  # share of training samples whose prompt shows another direction prior (answers unchanged; data/prior_dropout.py; not the paper's recipe)
mirror: 0.0  # probability that a training access shows the sample mirrored left-right (views, labels, waypoint y; data/mirror.py; not the paper's recipe)
max_length: null
resume: null  # a Lightning checkpoint (adapter + optimizer state) to resume from
eval_after: true  # closed-loop evaluation on the test splits after training
eval_splits: all
enabled: true  # false: evaluate the base model without training (zero-shot rows)
val_closed_loop: false  # also fly the held-out validation episodes of train (val_SR: the search objective)
# DAgger (Ross et al. 2011; not in the paper's recipe): after training, each round flies the
# policy on train episodes, relabels the visited states with the expert and trains on the
# aggregate (expert samples + every round's relabelled states). README "Training options".
dagger_rounds: 0  # 0: off
dagger_episodes: 64  # train episodes flown per round (never the held-out validation ones)
dagger_states_per_episode: 8  # relabelled states per flown episode, spread evenly (null: all)
dagger_epochs: 1  # passes over the aggregate per round (a fresh fit: own warmup + cosine)
dagger_max_samples: null  # cap on the relabelled samples of all rounds together (null: none)
dagger_teacher_stop: false  # true: a stop farther than eval.success_radius in a DAgger flight becomes the expert's next step
