# @package _global_
# The embedded learner's levers side by side over seeds (issue 12): the full variant fine-tuned
# from the random-init tiny model, from the pretrained base (recipe=plain), from the pretrained
# base with one DAgger round, at lr 1e-3, and from bases pretrained with dense grounding
# (linear patch embedding, or the conv patch stem), and that base fine-tuned with grounding terms
# beside eq. 13 (train.grounding), with one or two DAgger rounds on top, and one round whose flights go
# on past a wrong stop with the teacher's step (train.dagger_teacher_stop), and one with every budget doubled
# (a point on the learning curve, 21.5-25 min a job), and the default recipe with the vision tower frozen
# (model.freeze_vision; -4.9 pp overall, not adopted), and the default recipe at 192 px views (36 visual
# tokens a view, its own base), and the default recipe on a base pretrained on 4x the worlds (480: 4x the
# pretraining steps, its own base), and that row with the answers' waypoints to 1 decimal (the default since the
# fifteenth session) and its budgets doubled, with the teacher's step after a wrong stop, and with the
# decision tokens weighted 10x instead of 5x, and with the fine-tuning's target term weighted 3x, and with
# the mirror augmentation (train.mirror 0.5). The
# 4x-train-episodes row runs on its own benchmark, so apart:
#   dbfly-data generate benchmark=small_wide data.root=outputs/wide/benchmark
#   dbfly-train experiment=learner_levers 'hydra.sweeper.rows=["job=full_conv_dense_grounded_dagger_wide"]' \
#     data.root=outputs/wide/benchmark
# (its test splits are the small benchmark's, episode for episode, so dbfly-eval compare pairs them). One lever alone:
# 'hydra.sweeper.rows=["job=full_conv_dense"]'. Jobs run one at a time (basic launcher, both
# cores), so each job's time is its own. For SR alone, not a job's time, `hydra/launcher=local_parallel threads=1`
# runs two one-thread jobs at a time (eighteenth session: two x2 jobs side by side took 37.7-44.4 min, ~19-22 min a
# job, against ~26-31 min alone at two threads by the x2/default time ratio; ~1.2-1.6x a study's throughput, the
# render store warm at the top; one thread trains 0.75x as fast as two, `dbfly-bench 'bench.suites=[batch]'`;
# nineteenth session, measured side by side on one machine: 15.3-16.5 min a job two at a time against 10.8 min alone,
# 1.32-1.35x). A seed at one thread is another draw than at two (the reduction order: seed 6 of the default 22.7 against
# 16.0 % overall SR), so a study compares rows run at one thread count where it can. Run:
#   dbfly-train experiment=learner_levers data.root=outputs/demo/benchmark
#   dbfly-report report.sweep_dir=<sweep dir> report.studies=[learner_levers]
#   dbfly-eval compare +a=<sweep>/<full run> +b=<sweep>/<full_random_init run>   (paired, per seed)
# A variant under a lever's recipe: 'hydra.sweeper.rows=["variant=wo_smdc"]' recipe=grounded_dagger
defaults:
  - override /hydra/sweeper: dbfly_rows
  - override /recipe: plain  # the levers were measured against recipe=plain (the tiny default until 2026-12-17);
                            # its variant=full row is that default, and each job pins it too
study: learner_levers
hydra:
  mode: MULTIRUN
  sweeper:
    rows: [job=full_random_init, variant=full, job=full_dagger, job=full_lr1e-3, job=full_dense_base, job=full_conv_dense,
            job=full_conv_dense_lr1e-3, job=full_conv_dense_grounded,
            job=full_grounded, job=full_conv_dense_target, job=full_conv_dense_dense,
            job=full_conv_dense_grounded_dagger, job=full_conv_dense_grounded_dagger2,
            job=full_conv_dense_grounded_dagger_teacher, job=full_conv_dense_grounded_dagger_x2,
            job=full_frozen_vision, job=full_192px, job=full_pretrain_x4, job=full_pretrain_x8,
            job=full_decimals1, job=full_decimals1_x2,
            job=full_decimals1_teacher, job=full_decimals1_dw10, job=full_decimals1_tw3,
            job=full_decimals1_dw2p5, job=full_decimals1_prior50,
            job=full_decimals1_mirror]
    params:
      seed: 42,1,2
