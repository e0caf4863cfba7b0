"""A run stopped at once between an env step and that step's evaluation (a second Ctrl-C / SIGTERM, an error)
saves the step without its evaluation; the resumed run makes that evaluation first, so the learning curve has
every point it was asked for."""

import json

from small_run import small_config

from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train.checkpoint_manifest import MANIFEST_FILE, write_manifest
from cqnas_lerobot.train.cli import train
from cqnas_lerobot.train.run_log import read_jsonl


def as_a_stop_at_once_left_it(out, env_step: int):
    """The checkpoint at `env_step` made the newest, without the evaluation row of that step."""
    root = out / "checkpoints"
    folders = ckpt.checkpoint_folders(root)
    chosen = next(f for f in folders if f.name.endswith(f"_{env_step:07d}"))
    for newer in folders[folders.index(chosen) + 1 :]:
        for path in sorted(newer.rglob("*"), reverse=True):
            path.unlink() if path.is_file() else path.rmdir()
        newer.rmdir()
    state_file = chosen / ckpt.TRAINING_STATE_DIR / ckpt.RUN_STATE_FILE
    run_state = json.loads(state_file.read_text())
    evals = run_state["state"]["evals"]
    run_state["state"]["evals"] = [
        e for e in evals if not (e["phase"] == "online" and e["env_step"] == env_step)
    ]
    assert len(run_state["state"]["evals"]) == len(evals) - 1
    state_file.write_text(json.dumps(run_state))
    (chosen / MANIFEST_FILE).unlink()
    write_manifest(chosen)
    ckpt.point_last_at(root, chosen.name)


def test_the_evaluation_a_stop_skipped_is_made_on_resume(reach_state_dataset, tmp_path):
    out = tmp_path / "run"
    flags = dict(eval_freq=10, save_freq=10, keep_checkpoints=0)
    train(small_config(reach_state_dataset, out, **flags))
    points = [(e["phase"], e["env_step"]) for e in read_jsonl(out / "eval.jsonl")]
    assert points == [("offline", 0), ("online", 10), ("online", 20)]

    as_a_stop_at_once_left_it(out, env_step=10)
    train(small_config(reach_state_dataset, out, resume=True, **flags))
    evals = read_jsonl(out / "eval.jsonl")
    assert [(e["phase"], e["env_step"]) for e in evals] == points
    assert [e.get("final", False) for e in evals] == [True, False, True]
