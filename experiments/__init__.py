"""Experiment scripts (one command each); shared helpers in the experiments/common package."""
