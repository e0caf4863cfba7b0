# DatasetConfig for your own LeRobot v3 dataset (recorded with lerobot-record or converted).
# Pass it to the trainer; nothing in the code depends on camera names or state size.
#
# Hub id, or a local name. With `root` unset LeRobot looks in $HF_LEROBOT_HOME/<repo_id> and downloads
# from the hub when it is missing (needs network; these machines are offline: set root).
repo_id: my_user/my_robot_task
root: /path/to/my_robot_task          # the folder that holds meta/info.json
# Cameras to use, by bare name (wrist -> observation.images.wrist) or full key. null: all cameras; []: none.
camera_keys: [wrist, front]
# The proprioceptive state feature (any size). null: pixels only.
state_key: observation.state
action_key: action
# If set, must equal info.json's fps.
fps: null
# Only these episodes (null: all). Episodes shorter than 2 frames must be left out.
episodes: null
# Which episodes are successful demos (they get the demo flag and a sparse reward 1 on their last frame).
# The rule is cqnas_lerobot/data/labels.py; lerobot-train --policy.type=cqnas takes the same fields as
# --policy.success_from=... etc. and labels its batches the same way (datasets_cfg/README.md).
#   auto     - next.success if the dataset has it, else next.reward (> success_threshold), else all
#   column   - any True in `success_key`
#   reward   - any `reward_key` value above success_threshold
#   all      - every episode (teleoperated demos without labels)
#   episodes - exactly `success_episodes`
success_from: all
success_episodes: []
success_threshold: 0.0
# "success": CQN-AS's sparse success reward; "column": use `reward_key` as stored. Either way the last frame
# of a successful episode is terminal.
reward_from: success
reward_key: next.reward
success_key: next.success
require_demos: true
# Widen the action [min, max] by this fraction of the range on each side before scaling to [-1, 1].
action_margin: 0.2
# Resize frames at load (decoded once into a uint8 cache): int or [height, width]; null keeps the size.
image_size: 84
# Refuse to build a frame cache bigger than this (N frames x cameras x 3 x h x w bytes).
max_cache_gb: 8.0
video_backend: null
