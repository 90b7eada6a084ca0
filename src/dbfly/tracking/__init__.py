"""Tracking: MLflow runs and Rerun episode recordings (import the submodules directly;
this package imports nothing heavy)."""
