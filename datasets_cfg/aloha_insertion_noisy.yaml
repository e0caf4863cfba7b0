# cqnas-datagen preset: gym-aloha insertion (peg into socket), scripted expert in the end-effector sim,
# its joint trajectory replayed in the joint-space env through the 'noisy' noise model. LeRobot's aloha layout:
# observation.images.top (84x84 here, AV1 video), 14-dim observation.state and action (absolute joint
# targets, normalised grippers), 50 fps; plus next.reward / next.done / next.success.
#   cqnas-datagen --config_path=datasets_cfg/aloha_insertion_noisy.yaml
# Episode e places peg and socket as gym-aloha's reset(seed=seed + e) does (LeRobot's --env.type=aloha too).
# The 'dataset' section is also what the trainer reads: DatasetConfig.from_file(this file).
suite: aloha
task: insertion
num_episodes: 20
seed: 0
noise: noisy
noise_scale: 1.0
obs_type: pixels_agent_pos
cameras: [top]
image_size: 84
use_videos: true
max_episode_steps: 400
keep_failed: true
robot_type: aloha
dataset:
  repo_id: local/aloha_insertion_noisy
  root: outputs/datasets/aloha_insertion_noisy   # must not exist when generating
  camera_keys: [top]
  state_key: observation.state
  success_from: column          # next.success marks the successful (demo) episodes
  reward_from: success          # sparse reward 1 on the last frame of successful episodes
  action_margin: 0.1            # absolute joint targets: room beyond the demo range for online corrections
