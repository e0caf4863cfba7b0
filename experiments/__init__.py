"""Experiment scripts (one command each); shared helpers in experiments/common.py."""
