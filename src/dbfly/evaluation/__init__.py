"""Batched rollout engine, metrics, episode records and resume."""
