# cqnas-datagen preset: state only (39-dim), noisy operator. Cheap: about 1,000 steps/s.
task: drawer-open-v3
num_episodes: 20
seed: 0
noise: noisy
obs_type: state
state_type: full
max_episode_steps: 200
keep_failed: true
dataset:
  repo_id: local/metaworld_state_drawer-open_noisy
  root: outputs/datasets/metaworld_state_drawer-open_noisy
  camera_keys: []
  state_key: observation.state
  success_from: column
  reward_from: success
