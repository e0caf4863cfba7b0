"""The loading side: LeRobot dataset loading and validation (loader.py), its config (dataset_config.py), the
success / reward labels (labels.py), the samplers of batch_layout rows (sampler.py) and video frames.

Nothing is imported here: the policy imports labels.py alone, so LeRobot loading the plugin does not pull in
the loader, the sampler or video decoding. Import the submodules (`from cqnas_lerobot.data.loader import
load_dataset`)."""
