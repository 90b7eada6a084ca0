# Closed-loop protocol `dbfly` (PROTOCOL.md section 4).
batch_size: 16  # episodes flown at once; 1 gives the same records for a deterministic policy
max_steps: 100
success_radius: 10.0
no_progress_steps: 10
# release (as released): the last no_progress_steps distances (start included) never decrease, checked
# before the stop (a stop on that step fails; a hover ends after 9 flights) | best_distance: that many
# steps without a new best distance, checked after the stop
no_progress: release
max_abs: 100.0  # m; a body waypoint coordinate beyond this is a counted fault
num_shards: 1
shard_index: 0
rerun: first:10  # all | failures | none | first:N
sim_retries: 2  # re-runs of an episode from its start after a recoverable simulator fault, then sim_error
protocol: dbfly  # or dense (OSR over every executed position)
n_boot: 2000  # bootstrap resamples for the 95% intervals
progress: true
resume: strict  # strict: a resume under another fingerprint (policy, model, settings, data) is refused | force: resume anyway, noted in metrics.json
