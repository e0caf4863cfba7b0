"""experiments/campaign.py --launcher=submitit on submitit's local executor (what Slurm runs, on this machine):
two tiny runs as two jobs, their records gathered and reported, and a second launch that submits nothing."""

import json

import pytest
from test_experiment_scripts import TASK, TINY_CQNAS

from experiments import campaign
from experiments.common import cluster, run_paths


@pytest.mark.timeout(1800)  # each job process imports the whole stack: 6-19 min on the loaded 2 cores
def test_campaign_through_submitit_local_executor(tmp_path, monkeypatch, capsys):
    records = tmp_path / "records"
    argv = ["--seeds", "1", "--tasks", TASK, "--noises", "noisy", "--methods", "cqn", "cqnas_k4",
            "--offline_steps", "5", "--online_steps", "10", "--eval_freq", "5", "--eval_episodes", "1",
            "--records", str(records), "--launcher", "submitit", "--submitit_executor", "local",
            "--max_parallel", "2", "--slurm_time_min", "10"]  # fmt: skip
    # --inprocess: the tools run inside each job's process (no second interpreter start-up per run)
    passthrough = ["--pass", "--dataset_episodes", "3", "--cache", str(tmp_path / "datasets"), *TINY_CQNAS,
                   "--inprocess"]  # fmt: skip
    result = campaign.main([*argv, "--out", str(tmp_path / "out1"), "--no_eval_modes", *passthrough])
    kept = sorted(records.glob(f"noisy/runs/state/*/{TASK}/seed0.json"))
    assert [p.parts[-3] for p in kept] == ["cqn", "cqnas_k4"]
    for path in kept:
        record = json.loads(path.read_text())
        online = [e["env_step"] for e in record["curve"] if e["phase"] == "online"]
        assert record["env_steps"] == 10 and online == [5, 10]  # a learning curve, as in a local launch
    logs = sorted((tmp_path / "out1" / "submitit").glob("*_log.out"))
    assert len(logs) == 2  # one job per run, each with its own log (the local executor: one shared folder)
    assert any("final success" in log.read_text() for log in logs)
    assert len(result[f"noisy/{TASK}"]["summary"]) == 2  # the report after the jobs has both runs
    assert "2 runs to submit, 0 done" in capsys.readouterr().out

    def refuse(*args, **kwargs):
        raise AssertionError("a job was submitted")

    monkeypatch.setattr(cluster.submitit, "AutoExecutor", refuse)
    # a fresh --out (a fresh clone): the records count as done
    campaign.main([*argv, "--out", str(tmp_path / "out2"), "--no_eval_modes", *passthrough])
    assert "0 runs to submit, 2 done, 0 run elsewhere" in capsys.readouterr().out
    # with execution modes (the default) on records without per-mode results whose policies are on disk:
    # K=4's are owed, so submitted; CQN (one action per sequence) has one mode, its final evaluation
    with pytest.raises(AssertionError, match="a job was submitted"):
        campaign.main([*argv, "--out", str(tmp_path / "out2"), *passthrough])
    assert "1 runs to submit, 1 done" in capsys.readouterr().out
    # a run without a record whose lock another launch holds is left to it
    _, (run,) = campaign.main_comparison.plan(
        ["--seeds", "1", "--tasks", TASK, "--pixel_tasks", "none", "--methods", "cqn"]
    )
    run_paths(records / "noisy", run)[0].unlink()
    with cluster._lock(run_paths(tmp_path / "out2" / "noisy", run)[1]):  # campaign.py's --out per noise
        campaign.main([*argv, "--out", str(tmp_path / "out2"), "--no_eval_modes", *passthrough])
    assert "0 runs to submit, 1 done, 1 run elsewhere" in capsys.readouterr().out


def test_launcher_flags_are_campaign_flags():
    args = campaign.parse(["--launcher", "submitit", "--slurm_partition", "cpu", "--gpus_per_node", "1"])
    assert (args.launcher, args.slurm_partition, args.gpus_per_node, args.cpus_per_task) == (
        "submitit",
        "cpu",
        1,
        1,
    )
    assert campaign.parse([]).launcher == "local"
    with pytest.raises(SystemExit):
        campaign.parse(["--launcher", "ray"])
