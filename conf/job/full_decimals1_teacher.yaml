# @package _global_
# The default recipe (job=full_decimals1) with the teacher's step after a wrong stop in the DAgger flights
# (train.dagger_teacher_stop, policy/dagger_teacher.py): a stop decided farther than eval.success_radius from the
# target becomes one step of the expert's plan from there, and the learner flies on.
# Hypothesis, written before the run (sixteenth session): under the 1-decimal default wrong stops are the most
# common end (270 of 450 episodes over 3 seeds x 3 splits, median ~19 m from the target horizontally, ~8 m high).
# Under the 4-decimal recipe=grounded_dagger this lever was +1.3 pp overall (p 0.51): too small to resolve, but
# its mechanism aims at exactly this failure. A DAgger flight that stops 19 m short yields one relabelled state;
# flying on yields the learner's own states between there and the target, relabelled "stop: no" and, near the
# target, "stop: yes". Expect fewer wrong stops and overall SR +0-4 pp over 3 seeds against job=full_decimals1
# (outputs of the fifteenth session), at ~1 min more a job (longer round flights, a larger aggregate).
# Measured (sixteenth session, reports/benchmarks/issue12_learner.md): overall SR -0.9 pp [-4.9, +2.9] (p 0.74),
# Test SR 18 / 24 / 32 %; wrong stops 272 against 270 of 450: no effect on the stop, not adopted.
defaults:
  - full_decimals1
train:
  dagger_teacher_stop: true
job_name: full_decimals1_teacher
