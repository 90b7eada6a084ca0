# @package _global_
# job=full_conv_dense_grounded_dagger with the teacher's step after a wrong stop in the DAgger flights
# (train.dagger_teacher_stop, policy/dagger_teacher.py): a stop decided farther than eval.success_radius from
# the target becomes one step of the expert's plan from there, and the learner flies on.
# Hypothesis, written before the run: under recipe=grounded_dagger most failed Test episodes never come within
# 10 m, and most of those end by a stop 16-55 m away. A DAgger flight that stops there yields one relabelled
# state; flying on yields the learner's own states between that stop and the target, relabelled "not yet" and,
# near the target, "stop". Expect fewer far stops on Test and a higher SR on every split, at about a minute
# more per job (longer round flights, a larger aggregate).
defaults:
  - full_conv_dense_grounded_dagger
train:
  dagger_teacher_stop: true
job_name: full_conv_dense_grounded_dagger_teacher
