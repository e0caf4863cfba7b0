"""`make demo` (cqnas_lerobot/demo.py): its whole code path at a tiny size, its preset and its interval."""

import json
import re

import pytest

from cqnas_lerobot import demo

CURVE_ROW = re.compile(r"^\s+(offline|online)\s+\d+\s+\d+\s+\d\.\d\d \[\d\.\d\d, \d\.\d\d\]\s+\d+$", re.M)


def test_wilson_interval_known_values():
    assert demo.wilson_interval(10, 20) == pytest.approx((0.2993, 0.7007), abs=1e-4)
    assert demo.wilson_interval(0, 1) == pytest.approx((0.0, 0.7935), abs=1e-4)  # never zero-width
    assert demo.wilson_interval(20, 20) == pytest.approx((0.8389, 1.0), abs=1e-4)


def test_preset_curve_has_five_points_and_the_campaign_recipe():
    """The default run evaluates at the offline end and every eval_freq online env steps: >= 5 points."""
    cfg = json.loads(demo.TRAIN_PRESET.read_text())
    assert cfg["offline_steps"] < cfg["eval_freq"]  # no periodic offline point: the first point is the end
    assert 1 + cfg["online_steps"] // cfg["eval_freq"] >= 5
    assert cfg["env"]["task"] == demo.TASK and cfg["seed"] == 0 and cfg["utd_ratio"] == 0.5
    recipe = {"use_dueling": False, "use_distributional": False, "backup": "n_step", "n_step": 3,
              "critic_target_tau": 1.0, "critic_target_update_freq": 100}  # fmt: skip
    assert recipe.items() <= cfg["policy"].items()


def test_seed_from_the_environment(monkeypatch):
    monkeypatch.delenv("CQNAS_DEMO_SEED", raising=False)
    assert demo.parse_args([])[0].seed == 0
    monkeypatch.setenv("CQNAS_DEMO_SEED", "2")
    args, train_flags = demo.parse_args(["--online_steps=10"])
    assert args.seed == 2 and train_flags == ["--online_steps=10"]


@pytest.mark.slow
def test_demo_code_path_at_a_tiny_size(tmp_path, capsys):
    """datagen -> cqnas-train -> export -> lerobot-eval as subprocesses, as `make demo` runs them, then the
    printout: both successes with their Wilson intervals and episode counts, one curve row per evaluation."""
    online, every = 60, 20
    text = demo.main([
        f"--out={tmp_path}", "--seed=3", "--episodes=2", "--episode_length=30", "--lerobot_eval_episodes=1",
        "--offline_steps=4", f"--online_steps={online}", f"--eval_freq={every}", "--eval_episodes=2",
        "--video_episodes=0", "--batch_size=8",
    ])  # fmt: skip
    assert text in capsys.readouterr().out
    assert "push-v3, seed 3" in text
    interval = r"\d\.\d\d \[\d\.\d\d, \d\.\d\d\]"
    assert re.search(
        rf"success offline {interval}  after 4 offline updates  \(Wilson 95%, 2 eval episodes\)", text
    )
    assert re.search(
        rf"success online  {interval}  after {online} online env steps  \(Wilson 95%, 2 eval", text
    )
    assert re.search(rf"lerobot-eval    {interval}  over 1 episodes", text)
    rows = CURVE_ROW.findall(text)
    assert rows == ["offline"] + ["online"] * (online // every)
    (run_dir,) = (tmp_path / "runs").iterdir()
    assert run_dir.name.startswith("seed3-") and (run_dir / "learning_curve.png").stat().st_size > 0
    assert (run_dir / "lerobot_eval" / "eval_info.json").exists()
