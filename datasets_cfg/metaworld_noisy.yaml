# cqnas-datagen preset: Meta-World drawer-open, scripted expert through the 'noisy' noise model,
# 84x84 corner2 camera (AV1 video) + 39-dim state. Another task:
#   cqnas-datagen --config_path=datasets_cfg/metaworld_noisy.yaml --task=push-v3 \
#       --dataset.repo_id=local/metaworld_push_noisy --dataset.root=outputs/datasets/metaworld_push_noisy
# The 'dataset' section is also what the trainer reads: DatasetConfig.from_file(this file).
task: drawer-open-v3
num_episodes: 20
seed: 0
noise: noisy
noise_scale: 1.0
obs_type: pixels_agent_pos
state_type: full
cameras: [corner2]
image_size: 84
use_videos: true
max_episode_steps: 200
keep_failed: true
dataset:
  repo_id: local/metaworld_drawer-open_noisy
  root: outputs/datasets/metaworld_drawer-open_noisy   # must not exist when generating
  camera_keys: [corner2]
  state_key: observation.state
  success_from: column          # next.success marks the successful (demo) episodes
  reward_from: success          # sparse reward 1 on the last frame of successful episodes
  action_margin: 0.0            # actions are already in [-1, 1]
