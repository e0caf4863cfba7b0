# cqnas-datagen preset matching LeRobot's own `--env.type=metaworld` (lerobot/envs/metaworld.py):
# keys observation.image (corner2 moved and flipped as LeRobot does, LeRobot's render settings: shadows on)
# and the 4-dim observation.state (hand xyz + gripper), 80 fps. LeRobot evaluates at 480x480; rendering
# that with shadows runs at about 6 steps/s on a 2-core CPU, so this preset stores 128x128: the policy's
# processor resizes images to its own input size anyway. Set image_size: 480 for pixel-identical frames.
task: drawer-open-v3
num_episodes: 20
seed: 0
noise: noisy
obs_type: pixels_agent_pos
cameras: [corner2]
image_size: 128
lerobot_format: true
use_videos: true
max_episode_steps: 200
keep_failed: true
dataset:
  repo_id: local/metaworld_lerobot_drawer-open_noisy
  root: outputs/datasets/metaworld_lerobot_drawer-open_noisy
  camera_keys: [observation.image]
  state_key: observation.state
  success_from: column
  reward_from: success
