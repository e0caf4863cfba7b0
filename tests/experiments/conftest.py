import os

# Few bootstrap resamples for the summaries of the tiny runs (rliable's bootstrap is a Python loop); set
# before cqnas_lerobot.stats is imported. The statistics themselves are tested in tests/test_stats.py.
os.environ.setdefault("CQNAS_BOOTSTRAP_REPS", "100")
