"""What serves only the ACT baseline: two LeRobot plugins that lerobot-train / lerobot-eval import by module
path (`--env.discover_packages_path`, `--dataset.discover_packages_path`).

act_state_env: `--env.type=cqnas_metaworld_envstate`, the project's env with the state copied into
    observation.environment_state (LeRobot's ACT needs an image or an environment state).
memory_columns: LeRobot's dataset reader answers numeric delta-timestamp queries from columns in memory.
"""
