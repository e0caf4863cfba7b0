"""The making side: `cqnas-datagen` (cli.py) writes noisy scripted demonstrations as LeRobot v3 datasets.

config.py says what to generate; writer.py is the one dataset writer (create or continue, run lock, stop on
a signal, finalise), resume.py keeps a dataset continuable after a kill -9; each suite only makes episodes
from seeds: metaworld.py, aloha.py (with its scripted expert, aloha_expert.py), both through the human-like
noise model (noise.py). The loading side is cqnas_lerobot.data. Nothing is imported here.
"""
