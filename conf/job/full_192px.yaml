# @package _global_
# The default recipe (recipe=grounded_dagger, as job=full_conv_dense_grounded_dagger) at 192 px views
# instead of 128: (192/32)^2 = 36 visual tokens a view instead of 16, on a base pretrained at 192 px (its own
# hash, built once). Issue 12, item 3 ("8 px patches": more visual tokens); Qwen3-VL-8B sees the
# benchmark's views at far more tokens than 16.
# Hypothesis, written before the run (twelfth session): the default's failures are distance misjudged from
# the views. Its wrong stops end ~20 m from the target horizontally and ~10 m above it, and 27-37 % of its
# episodes end by flying into the ground or an object after descending too early. At 70 m a car is ~4 px
# wide at 128 px and ~6 px at 192 px; the conv stem + dense base sees 4-12 px objects (vision probe), so the
# target becomes legible from ~1.5x farther, and its vertical place in the front view (what forward vs
# forward_down turns on) is read on a 6x6 grid instead of 4x4. Expect fewer wrong stops and ground
# collisions and +3-6 pp overall SR, at ~1.6x the step time; to count as more than compute it must beat the
# twice-the-compute row (+2.9 pp overall on the small benchmark, eighth session).
defaults:
  - full_conv_dense_grounded_dagger
model:
  image_size: 192
job_name: full_192px
