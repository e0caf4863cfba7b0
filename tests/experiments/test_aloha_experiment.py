"""experiments/aloha_transfer_cube.py end to end on a tiny budget (2 generated transfer-cube episodes, 20-step
episodes, a few updates): the online run, the offline-only control at equal updates, ACT by lerobot-train +
lerobot-eval, and lerobot-eval --env.type=aloha (gym-aloha as LeRobot ships it) on the online export."""

import json

from experiments import aloha_transfer_cube


def test_aloha_transfer_cube_tiny(tmp_path):
    out = tmp_path / "aloha"
    aloha_transfer_cube.main([
        "--dataset_episodes", "2", "--offline_steps", "4", "--online_steps", "20", "--eval_freq", "10",
        "--eval_episodes", "1", "--lerobot_aloha_episodes", "1", "--set", "env.episode_length=20",
        "--set", "batch_size=8", "--set", "log_freq=5", "--act_set", "policy.dim_model=32",
        "--act_set", "policy.dim_feedforward=64", "--out", str(out), "--cache", str(tmp_path / "cache"),
        "--inprocess",
    ])  # fmt: skip
    results = json.loads((out / "results.json").read_text())
    runs = {r["method"]: r for r in results["runs"]}
    assert not list(out.glob("runs/**/*.failed.txt"))
    assert set(runs) == {"cqnas_online", "cqnas_offline_only", "act", "lerobot_eval_aloha"}
    online, control = runs["cqnas_online"], runs["cqnas_offline_only"]
    assert online["updates"] == control["updates"] == runs["act"]["updates"] == 24  # equal updates
    assert online["env_steps"] == 20 and control["env_steps"] == 0
    assert [e["env_step"] for e in online["curve"] if e["phase"] == "online"] == [10, 20]  # a learning curve
    assert "--env.type=cqnas_aloha" in runs["act"]["command"]  # ACT evaluated where CQN-AS is
    check = runs["lerobot_eval_aloha"]
    assert "--env.type=aloha" in check["command"] and len(check["final_successes"]) == 1
    assert check["policy_dir"] == online["policy_dir"]
    assert (out / "aloha_transfer_cube.png").stat().st_size > 5_000
