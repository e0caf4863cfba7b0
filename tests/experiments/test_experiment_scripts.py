"""Every experiment script end to end on a tiny budget, so none of them rots: 1 seed, push-v3, a 3-episode
dataset, 5 offline updates, 10 online steps, one 20-step evaluation episode, tiny networks. In-process
(--inprocess: no interpreter start-up per run) except the backups test, which covers the subprocess path."""

import json
import shutil
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from experiments import backups, common, compute, execution_modes, main_comparison, noise_sweep

TASK = "push-v3"
TINY_CQNAS = ["--set", "policy.hidden_dim=32", "--set", "batch_size=16", "--set", "env.episode_length=20",
              "--set", "log_freq=5"]  # fmt: skip
TINY_ACT = ["--act_set", "policy.dim_model=32", "--act_set", "policy.dim_feedforward=64", "--act_set",
            "policy.n_encoder_layers=1", "--act_set", "policy.n_vae_encoder_layers=1"]  # fmt: skip

HALF_UTD = ["--set", "utd_ratio=0.5"]  # the state recipe's: one update every second env step


def tiny(out: Path, cache: Path, *extra: str, inprocess: bool = True) -> list[str]:
    return [
        "--seeds", "1", "--tasks", TASK, "--offline_steps", "5", "--online_steps", "10",
        "--eval_episodes", "1", "--dataset_episodes", "3", "--out", str(out), "--cache", str(cache),
        *TINY_CQNAS, *(["--inprocess"] if inprocess else []), *extra,
    ]  # fmt: skip


def check_outputs(out: Path, name: str, n_runs: int) -> dict:
    results = json.loads((out / "results.json").read_text())
    assert len(results["runs"]) == n_runs
    assert not list(out.glob("runs/**/*.failed.txt"))
    assert not list(out.rglob("*.tmp"))  # atomic writes left nothing behind
    summary = (out / "summary.md").read_text()
    assert f"experiments/{name}.py" in summary and "IQM final success [95% CI]" in summary
    assert (out / f"{name}.png").stat().st_size > 5_000
    for run in results["runs"]:
        assert 0.0 <= run["final_success"] <= 1.0 and run["command"]
    return results


@contextmanager
def nothing_runs():
    """Fail if any tool (cqnas-train, cqnas-datagen, lerobot-train, lerobot-eval) is launched."""

    def refuse(tool, args, *rest, **kwargs):
        raise AssertionError(f"{tool} ran again: {' '.join(args)}")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(common.launch, "run_tool", refuse)
        yield


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("datasets")


@pytest.fixture(scope="module")
def main_out(tmp_path_factory, cache) -> Path:
    out = tmp_path_factory.mktemp("main_comparison")
    argv = tiny(
        out, cache, "--pixel_tasks", "none", "--methods", "cqnas_k16", "cqn", "act", *HALF_UTD, *TINY_ACT
    )
    main_comparison.main(argv)
    return out


def test_main_comparison_and_resume(main_out, cache):
    results = check_outputs(main_out, "main_comparison", 3)
    by_method = {r["method"]: r for r in results["runs"]}
    assert by_method["cqnas_k16"]["K"] == 16 and by_method["cqn"]["K"] == 1
    assert by_method["cqnas_k16"]["updates"] == 5 + 10 // 2 and by_method["cqnas_k16"]["env_steps"] == 10
    act = by_method["act"]  # as many updates as the critics (offline + utd_ratio x online), same samples
    assert act["updates"] == by_method["cqn"]["updates"] == 10
    assert act["batch_size"] == 32 and "lerobot-eval" in act["command"]
    assert "cqnas_metaworld_envstate" in act["command"]  # state-only ACT through the plugin env
    assert "--dataset.discover_packages_path=experiments.baselines.memory_columns" in act["command"]
    assert len(act["final_successes"]) == 1
    assert not (Path(by_method["cqn"]["run_dir"]) / "checkpoints").exists()  # policy/ only
    assert (Path(by_method["cqn"]["policy_dir"]) / "model.safetensors").is_file()
    # resumable: every run's JSON exists, so a rerun trains nothing
    jsons = sorted(main_out.glob("runs/*/*/*/seed0.json"))
    stamps = [p.stat().st_mtime_ns for p in jsons]
    with nothing_runs():
        main_comparison.main(
            tiny(main_out, cache, "--pixel_tasks", "none", "--methods", "cqnas_k16", "cqn", "act", *HALF_UTD)
        )
    assert [p.stat().st_mtime_ns for p in jsons] == stamps


def test_interrupted_act_run_goes_on_from_its_last_checkpoint(cache, tmp_path, monkeypatch):
    """An ACT run stopped between lerobot-train checkpoints (a session ending) is resumed by the next
    launch with lerobot-train --resume, not trained again from scratch. As subprocesses, the way the
    campaign runs them: both launches load the dataset plugin from the project root."""
    monkeypatch.setattr(common.act, "ACT_SAVE_FREQ", 5)
    argv = tiny(tmp_path, cache, "--pixel_tasks", "none", "--methods", "act", *TINY_ACT, inprocess=False)
    main_comparison.main(argv)
    run_dir = tmp_path / "runs/state/act" / TASK / "seed0"
    checkpoints = run_dir / "train" / "checkpoints"
    assert sorted(p.name for p in checkpoints.iterdir()) == ["000005", "000010", "000015", "last"]
    # as if stopped after the 10-update checkpoint: the last one and the run's record never written
    shutil.rmtree(checkpoints / "000015")
    (checkpoints / "last").unlink()
    (checkpoints / "last").symlink_to("000010")
    (tmp_path / "runs/state/act" / TASK / "seed0.json").unlink()
    shutil.rmtree(run_dir / "eval")
    first = (checkpoints / "000005" / "pretrained_model" / "model.safetensors").stat().st_mtime_ns
    main_comparison.main(argv)
    assert (checkpoints / "last").resolve().name == "000015"
    assert (checkpoints / "000005" / "pretrained_model" / "model.safetensors").stat().st_mtime_ns == first
    assert len((run_dir / "train_wall_s.txt").read_text().split()) == 2  # two launches, one run
    plugin_line = "experiments.baselines.memory_columns: LeRobot's dataset reader answers numeric queries"
    assert plugin_line in (run_dir / "train.log").read_text()
    assert plugin_line in (run_dir / "train_resume_10.log").read_text()
    record = json.loads((tmp_path / "runs/state/act" / TASK / "seed0.json").read_text())
    assert record["updates"] == 15 and record["train_wall_s"] > 0


def test_interrupted_critic_run_goes_on_from_its_last_checkpoint(cache, tmp_path, monkeypatch):
    """A state cqnas-train run stopped mid-way (a session ending) is resumed from its last checkpoint (one
    every eval_freq env steps) with cqnas-train --resume, and its wall-clock sums the launches."""
    monkeypatch.setattr(common.spec, "KEEP_CHECKPOINTS", True)
    argv = tiny(
        tmp_path,
        cache,
        "--pixel_tasks",
        "none",
        "--methods",
        "cqn",
        "--eval_freq",
        "5",
        *HALF_UTD,
        inprocess=False,
    )
    main_comparison.main(argv)
    run_dir = tmp_path / "runs/state/cqn" / TASK / "seed0"
    checkpoints = run_dir / "checkpoints"
    tags = [p.name for p in sorted(checkpoints.iterdir()) if not p.is_symlink()]
    assert tags[-2:] == ["0000007_0000005", "0000010_0000010"]  # update_envstep: env steps 5 and 10
    first_curve = json.loads((tmp_path / "runs/state/cqn" / TASK / "seed0.json").read_text())["curve"]
    # as if stopped after env step 5: no last checkpoint, no summary, no record
    shutil.rmtree(checkpoints / tags[-1])
    (checkpoints / "last").unlink()
    (checkpoints / "last").symlink_to(tags[-2])
    (run_dir / "summary.json").unlink()
    (tmp_path / "runs/state/cqn" / TASK / "seed0.json").unlink()
    main_comparison.main(argv)
    assert "--resume=true" in (run_dir.parent / f"seed0.resume_{tags[-2]}.log").read_text()
    record = json.loads((tmp_path / "runs/state/cqn" / TASK / "seed0.json").read_text())
    assert record["updates"] == 5 + 10 // 2 and record["env_steps"] == 10
    assert [e["env_step"] for e in record["curve"]] == [e["env_step"] for e in first_curve]
    assert len((run_dir.parent / "seed0.wall_s.txt").read_text().split()) == 2 and record["wall_s"] > 0
    assert record["launches"] == record["counted_launches"] == 2


def test_execution_modes_of_main_policies(main_out, cache, tmp_path):
    out = tmp_path / "modes"
    execution_modes.main(tiny(out, cache, "--cqnas_k", "16", "--reuse_from", str(main_out), *HALF_UTD))
    results = check_outputs(out, "execution_modes", 1 + len(execution_modes.MODES))
    settings = [r["setting"] for r in results["runs"]]
    assert settings == [execution_modes.TRAINED, *execution_modes.MODES]
    assert "cqnas_k16" in results["runs"][0]["reused_from"]  # trained once, by the main comparison
    # the same policy through lerobot-eval --policy.execution=... overrides
    out2 = tmp_path / "modes_lerobot_eval"
    execution_modes.main(tiny(out2, cache, "--cqnas_k", "16", "--reuse_from", str(main_out), *HALF_UTD,
                              "--modes", "open_loop", "--lerobot_eval"))  # fmt: skip
    run = check_outputs(out2, "execution_modes", 2)["runs"][1]
    assert "--policy.execution=open_loop" in run["command"]


def test_noise_sweep_reusing_main_runs(main_out, cache, tmp_path):
    out = tmp_path / "noise"
    argv = tiny(
        out, cache, "--noises", "clean", "noisy", "--cqnas_k", "16", "--reuse_from", str(main_out), *HALF_UTD
    )  # the main runs' budget: the same command, so they are reused
    noise_sweep.main(argv)
    results = check_outputs(out, "noise_sweep", 4)
    assert [g["noise"] for g in results["gaps"]] == ["clean", "noisy"]
    assert [r["dataset"]["noise"] for r in results["runs"]] == ["clean", "clean", "noisy", "noisy"]
    # the noisy runs are the main comparison's (same cqnas-train command up to --output_dir): not rerun
    reused = [r.get("reused_from", "") for r in results["runs"]]
    assert not reused[0] and not reused[1]
    assert str(main_out) in reused[2] and "cqnas_k16" in reused[2] and "/cqn/" in reused[3]


def test_backups_subprocess(cache, tmp_path):
    out = tmp_path / "backups"
    backups.main(tiny(out, cache, "--methods", "chunked", inprocess=False))
    run = check_outputs(out, "backups", 1)["runs"][0]
    assert (
        run["launcher"] == "subprocess" and run["wall_s"] > 0 and "--policy.backup=chunked" in run["command"]
    )
    assert (Path(run["run_dir"]).with_name("seed0.log")).stat().st_size > 0


def test_compute_from_results(main_out, cache, tmp_path):
    out = tmp_path / "compute"
    argv = tiny(out, cache, "--results_from", str(main_out), "--methods", "cqnas_k16", "cqn", "act",
                "--bench_repeats", "1", *TINY_ACT)  # fmt: skip
    compute.main(argv)
    results = check_outputs(out, "compute", 3)
    assert [b["method"] for b in results["bench"]] == ["cqnas_k16", "cqn", "act"]
    assert all(b["s_per_update"] > 0 and b["params"] > 0 for b in results["bench"])
    work = {b["method"]: b.get("gflop_per_update") for b in results["bench"]}
    assert work["cqnas_k16"] > 4 * work["cqn"] > 0  # the critic's work grows with K (L x K rows per sample)


def test_statistics_helpers():
    runs = [{"task": t, "seed": s, "final_success": v} for t, vals in (("a", [0, 0.2, 1]), ("b", [1, 1, 1]))
            for s, v in enumerate(vals)]  # fmt: skip
    assert common.score_matrix(runs, "final_success").shape == (2, 3)
    assert common.score_matrix(runs[:-1], "final_success").shape == (1, 5)  # ragged: one stratum
    iqm, low, high = common.iqm_ci(runs, "final_success")
    assert low <= iqm <= high
    gap, low, high = common.iqm_gap_ci(runs, [{**r, "final_success": 0.0} for r in runs])
    assert gap == pytest.approx(iqm) and low <= gap <= high
    assert np.isnan(common.iqm_ci([], "final_success")[0])
    assert common.parse_seeds("3") == [0, 1, 2] and common.parse_seeds("0,4") == [0, 4]
    assert common.parse_seeds("0,") == [0]
    for no_seed in ("0", "", "-1,", "two"):  # `--seeds 0` meant seed 0 but ran nothing, silently
        with pytest.raises(SystemExit, match="--seeds .*runs no seed"):
            common.parse_seeds(no_seed)
    assert common.parse_overrides(["--a.b=1", "c=x=y"]) == {"a.b": "1", "c": "x=y"}


def test_campaign_keeps_records_and_continues_from_them(tmp_path, cache):
    """Records survive the run folder (a fresh clone has results/ only): a second invocation with an empty
    --out trains nothing, and the report has the comparisons, curves and profiles."""
    from experiments import campaign
    from experiments.common.modes import CQNAS_MODES

    records = tmp_path / "records"
    argv = ["--seeds", "1", "--tasks", TASK, "--noises", "noisy", "--methods", "cqnas_k4", "cqn", "cqnas_k1",
            "--offline_steps", "5", "--online_steps", "10", "--eval_freq", "5", "--eval_episodes", "1",
            "--records", str(records)]  # fmt: skip
    passthrough = ["--pass", "--dataset_episodes", "3", "--cache", str(cache), *TINY_CQNAS, "--inprocess"]
    result = campaign.main([*argv, "--out", str(tmp_path / "out1"), *passthrough])
    kept = sorted(records.glob("noisy/runs/*/*/*/seed0.json"))
    assert len(kept) == 3
    modes = {p.parts[-3]: set(json.loads(p.read_text()).get("modes", {})) for p in kept}
    assert modes == {"cqn": set(), "cqnas_k1": set(), "cqnas_k4": set(CQNAS_MODES)}  # K=1: its one evaluation
    curve = json.loads(kept[0].read_text())["curve"]
    assert [e["env_step"] for e in curve if e["phase"] == "online"] == [5, 10]  # a learning curve
    comps = result[f"noisy/{TASK}"]["comparisons"]  # against the CQN baseline and the K=1 ablation
    assert [(c["a"], c["b"]) for c in comps] == [("cqnas_k4", "cqn"), ("cqnas_k4", "cqnas_k1")]
    assert all(len(c["iqm_diff"]) == 3 for c in comps)
    assert (records / f"curves_noisy_{TASK}.png").stat().st_size > 5_000
    assert (records / "profiles_noisy.png").stat().st_size > 5_000
    with nothing_runs():
        campaign.main([*argv, "--out", str(tmp_path / "out2"), *passthrough])
    assert len(sorted((tmp_path / "out2").glob("noisy/runs/*/*/*/seed0.json"))) == 3
    # a launch for another noise keeps this noise's tables in the summary (a one-cell launch rewrites it), and
    # a level outside the campaign's NOISES that has records (`--noises clean`) keeps its tables too
    shutil.copytree(records / "noisy", records / "clean")
    result = campaign.main(["--report_only", "--noises", "very_noisy", "--records", str(records)])
    summary = (records / "summary.md").read_text()
    assert f"noisy/{TASK}" in result and f"## {TASK}, noisy demos" in summary
    assert f"clean/{TASK}" in result and f"## {TASK}, clean demos" in summary


def test_an_act_record_takes_the_results_of_the_policy_on_its_disk(main_out, cache, tmp_path):
    """An ACT record measured on another machine, whose policy folder now holds an ACT trained again here
    (for a BC prior's run) that evaluates differently: filling in its modes also makes its results those of
    the policy on disk, and keeps the earlier ones."""
    act_path = next(main_out.glob("runs/state/act/*/seed0.json"))
    here = json.loads(act_path.read_text())
    here.pop("modes", None)
    other = [not s for s in here["final_successes"]]  # what the other machine's ACT did
    elsewhere = {**here, "final_successes": other, "final_success": float(np.mean(other))}
    out = tmp_path / "out"
    (out / act_path.relative_to(main_out)).parent.mkdir(parents=True)
    (out / act_path.relative_to(main_out)).write_text(json.dumps(elsewhere))
    main_comparison.main(
        tiny(out, cache, "--pixel_tasks", "none", "--methods", "act", "--eval_modes", *HALF_UTD, *TINY_ACT)
    )
    record = json.loads((out / act_path.relative_to(main_out)).read_text())
    assert record["final_successes"] == record["modes"]["ensemble16"]["successes"] == here["final_successes"]
    assert record["offline_success"] == record["final_success"] == here["final_success"]
    assert record["earlier_run"]["final_successes"] == other


def test_a_run_whose_policy_is_gone_is_trained_again_for_its_modes(tmp_path, cache):
    """A committed record without per-mode results, on a machine without its run folder: --eval_modes alone
    trains nothing (the policy is gone); with --rerun_for_modes the run is trained again, every mode is
    evaluated, and the earlier result is kept in the record."""
    from experiments import campaign
    from experiments.common.modes import CQNAS_MODES

    records = tmp_path / "records"
    argv = ["--seeds", "1", "--tasks", TASK, "--noises", "noisy", "--methods", "cqnas_k4", "--offline_steps", "5",
            "--online_steps", "10", "--eval_episodes", "1", "--records", str(records)]  # fmt: skip
    passthrough = ["--pass", "--dataset_episodes", "3", "--cache", str(cache), *TINY_CQNAS, "--inprocess"]
    # a record from before execution modes
    campaign.main([*argv, "--out", str(tmp_path / "out1"), "--no_eval_modes", *passthrough])
    path = next(records.glob("noisy/runs/*/cqnas_k4/*/seed0.json"))
    before = json.loads(path.read_text())
    shutil.rmtree(tmp_path / "out1")  # the policy folder is gone, the record stays
    with nothing_runs():
        campaign.main([*argv, "--out", str(tmp_path / "out2"), *passthrough, "--eval_modes"])
    assert "modes" not in json.loads(path.read_text())
    campaign.main([*argv, "--out", str(tmp_path / "out3"), *passthrough, "--eval_modes", "--rerun_for_modes"])
    after = json.loads(path.read_text())
    assert set(after["modes"]) == set(CQNAS_MODES)
    assert after["earlier_run"]["final_success"] == before["final_success"]
    assert after["earlier_run"]["command"] == before["command"]
    assert str(tmp_path / "out3") in after["policy_dir"]


def test_an_act_training_stopped_part_way_owes_a_rerun_not_modes(tmp_path):
    """A record whose ACT folder holds the checkpoint of a retraining stopped part-way (checkpoints/last ->
    001000 of its 5300 updates) is not the policy it measured: --rerun_for_modes trains it on (train_act
    resumes from that checkpoint) instead of evaluating that checkpoint's modes as the run's."""
    from argparse import Namespace

    from experiments.common import runs
    from experiments.common.spec import Method, Run

    checkpoints = tmp_path / "train" / "checkpoints"
    (checkpoints / "001000" / "pretrained_model").mkdir(parents=True)
    (checkpoints / "last").symlink_to("001000")
    record = {"updates": 5300, "policy_dir": str(checkpoints / "last" / "pretrained_model")}
    run = Run("state", Method("act", "ACT", kind="act"), TASK, 0)
    args = Namespace(eval_modes=True, rerun_for_modes=True)
    assert not runs._modes_owed(args, run, record) and runs._rerun_owed(args, run, record)
    (checkpoints / "005300" / "pretrained_model").mkdir(parents=True)
    (checkpoints / "last").unlink()
    (checkpoints / "last").symlink_to(
        "005300"
    )  # the finished training: its modes are evaluated, nothing rerun
    assert runs._modes_owed(args, run, record) and not runs._rerun_owed(args, run, record)


def test_compare_records_reads_record_folders(tmp_path, capsys):
    from cqnas_lerobot.stats import iqm
    from experiments import compare_records

    a, b = [0.7, 0.8, 0.9, 0.8], [0.1, 0.5, 0.4, 0.3]
    for name, finals in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        for seed, final in enumerate(finals):
            (tmp_path / name / f"seed{seed}.json").write_text(
                json.dumps({"seed": seed, "final_success": final})
            )
    ref, other = compare_records.main([str(tmp_path / "a"), str(tmp_path / "b")])
    assert other["diff"][0] == pytest.approx(iqm(np.array(a)) - iqm(np.array(b)))
    assert other["p_improve"][0] == 1.0 and "p_improve" not in ref
    assert "+0.45" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="no seed.*json run records in"):
        compare_records.main([str(tmp_path / "empty")])


def test_offline_phase_is_an_offline_learning_curve(tmp_path, cache):
    """An offline-only run (no online env steps) is evaluated every --eval_freq updates, and the summary
    lists each evaluation per run."""
    from experiments import offline_phase

    out = tmp_path / "offline"
    argv = tiny(out, cache, "--methods", "recipe", "--offline_steps", "4", "--online_steps", "0",
                "--eval_freq", "2")  # fmt: skip
    offline_phase.main(argv)
    (run,) = check_outputs(out, "offline_phase", 1)["runs"]
    assert [(e["phase"], e["update"]) for e in run["curve"]] == [("offline", 2), ("offline", 4)]
    assert run["env_steps"] == 0 and run["updates"] == 4
    assert "| 2 / 4 updates |" in (out / "summary.md").read_text()


def test_demo_fit_reads_a_finished_run(main_out, capsys):
    """The greedy-vs-demonstrated read-out of a trained critic, split by the dataset's success flag."""
    from experiments import demo_fit

    run = next(p.parent for p in sorted(main_out.glob("runs/state/cqn*/*/seed0/policy")))
    (fit,) = demo_fit.main([str(run)])
    assert fit["demos"]["episodes"] + fit["failed"]["episodes"] == 3  # the tiny dataset's episodes
    for part in ("demos", "failed"):
        if fit[part]["episodes"]:
            assert 0.0 <= fit[part]["coarse_disagree"] <= 1.0 and 0.0 <= fit[part]["action_gap"] <= 2.0
    assert str(run) in capsys.readouterr().out
    with pytest.raises(SystemExit, match="neither a finished cqnas-train run"):
        demo_fit.main([str(main_out)])


def test_demo_fit_reads_act_like_lerobot_acts(main_out):
    """ACT's read-out equals a frame-by-frame reference: LeRobot's own select_action on one observation at a
    time (a fresh queue each frame, so its first chunk action), scaled with the dataset's action min / max
    and binned by hand; chunk step k against the demo k steps later, inside the episode only."""
    import torch
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors

    from experiments import demo_fit

    (run,) = sorted(main_out.glob("runs/state/act/*/seed0"))
    policy_dir = run / demo_fit.ACT_POLICY
    table = demo_fit.act_table(policy_dir, bins=5)
    data = demo_fit.act_training_data(policy_dir)
    policy = ACTPolicy.from_pretrained(policy_dir).eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(policy_dir))
    low, high = (np.asarray(data.meta_stats["action"][k], np.float64) for k in ("min", "max"))

    def scaled(a):
        return np.clip(2 * (np.asarray(a, np.float64).ravel() - low) / (high - low) - 1, -1, 1)

    start = 0
    for ep, length in enumerate(data.episode_lengths):
        differs, gaps = [], {k: [] for k in range(4)}
        for t in range(start, start + length):
            obs = pre({"observation.state": torch.from_numpy(data.states[t]),
                       "observation.environment_state": torch.from_numpy(data.states[t])})  # fmt: skip
            policy.reset()
            with torch.no_grad():
                act = scaled(post(policy.select_action(obs)))
                chunk = policy.predict_action_chunk(obs)[0]
            demo = scaled(data.actions[t])
            coarse = [np.minimum(np.floor((x + 1) / 2 * 5), 4) for x in (act, demo)]
            differs.append(bool((coarse[0] != coarse[1]).any()))
            for k in range(4):
                if t + k < start + length:
                    later = act if k == 0 else scaled(post(chunk[k][None]))
                    gaps[k].append(np.abs(later - scaled(data.actions[t + k])).mean())
        start += length
        assert table.disagree_fraction[ep] == pytest.approx(np.mean(differs))
        for k in range(4):
            assert table[f"action_gap_k{k}_mean"][ep] == pytest.approx(np.mean(gaps[k]), abs=1e-5)
        assert table.success[ep] == bool(data.episode_success[ep])
    (fit,) = demo_fit.main([str(run)])
    assert fit["demos"]["episodes"] + fit["failed"]["episodes"] == len(data.episode_lengths)
    assert len(fit["demos"]["action_gap_by_k"]) == 4


def test_parallel_launches_share_one_dataset_generation(tmp_path, capsys):
    """Two launches at once (one per core, as the campaign runs) ask for the same uncached dataset: one
    generates it, the other waits and reads it; neither deletes the other's half-written copy."""
    from concurrent.futures import ThreadPoolExecutor
    from types import SimpleNamespace

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    args = SimpleNamespace(cache=tmp_path, dataset_episodes=2, inprocess=False)  # cqnas-datagen subprocesses
    with ThreadPoolExecutor(2) as pool:
        first, second = pool.map(lambda _: common.dataset(args, TASK, "noisy", "state"), range(2))
    assert first == second and capsys.readouterr().out.count("cqnas-datagen ...") == 1  # generated once
    assert LeRobotDataset(first.repo_id, root=first.root).meta.total_episodes == 2
    assert not list(tmp_path.glob(".tmp-*"))


def test_a_cell_launched_twice_runs_once(tmp_path, capsys):
    """The same cell launched again while it trains (a queue and a hand launch) is skipped, not resumed from
    the same checkpoint by a second process; the first launch's record is the only one."""
    from types import SimpleNamespace

    args = SimpleNamespace(out=tmp_path / "out", records=tmp_path / "records")
    run = common.Run("state", common.Method("cqnas_k4", "CQN-AS K=4"), TASK, seed=0)
    trained = []

    def second_launch(args_, run_, run_dir):
        trained.append("second")
        return {"final_success": 0.0}

    def first_launch(args_, run_, run_dir):
        trained.append("first")
        assert common.execute(args, [run], train_fn=second_launch) == []  # while the first one trains
        return {"final_success": 0.5}

    assert [r["final_success"] for r in common.execute(args, [run], train_fn=first_launch)] == [0.5]
    assert trained == ["first"]
    assert "skipped, another launch is running it" in capsys.readouterr().out
    assert common.execute(args, [run], train_fn=second_launch)[0]["final_success"] == 0.5  # done already
    assert trained == ["first"]


def test_closed_loop_fit_replays_the_runs_evaluation(main_out, tmp_path):
    """closed_loop_fit rolls out the very episodes the project's evaluation runs (same env, seeds and acting):
    its executed-action gap equals one computed by hand along evaluate()'s own rollout, with the expert read
    through the vector env; the demo-state and nearest-demo numbers equal brute-force references."""
    import torch
    from lerobot.policies.factory import make_pre_post_processors

    from cqnas_lerobot.envs.configs import CQNASMetaWorldEnvConfig
    from cqnas_lerobot.envs.metaworld_env import MetaWorldEnv
    from cqnas_lerobot.envs.vector import make_vector_env
    from cqnas_lerobot.policy import CQNASPolicy
    from cqnas_lerobot.train.evaluate import evaluate
    from cqnas_lerobot.train.rollout import Actor
    from experiments import closed_loop_fit

    run = next(p.parent for p in sorted(main_out.glob("runs/state/cqn/*/seed0/policy")))
    (fit,) = closed_loop_fit.main([str(run), "--episodes", "2", "--records", str(tmp_path)])
    assert json.loads(next(tmp_path.glob("*.json")).read_text())["success_rate"] == fit["success_rate"]

    policy = CQNASPolicy.from_pretrained(run / "policy").eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(run / "policy"))
    env = json.loads((run / "train_config.json").read_text())["env"]
    envs = make_vector_env(1, False, **CQNASMetaWorldEnvConfig(task=env["task"], episode_length=env["episode_length"],
                                                               obs_type="state", state_type="full").gym_kwargs)  # fmt: skip
    executed, expert = [], []

    class Recording(Actor):
        def __call__(self, obs, explore, tasks=None):
            expert.append(np.stack(envs.call("expert_action"))[0])
            executed.append(super().__call__(obs, explore, tasks)[0])
            return executed[-1][None]

    torch.manual_seed(0)  # as closed_loop_fit (a tiny critic breaks ties between equal bins at random)
    result = evaluate(Recording(policy, pre, post), envs, 2, closed_loop_fit.EVAL_SEED)
    envs.close()
    assert [e["length"] for e in fit["per_episode"]] == result["lengths"]
    assert [e["success"] for e in fit["per_episode"]] == result["successes"]
    gap = np.abs(np.stack(executed) - np.stack(expert))
    assert fit["closed_loop"]["all"]["executed_gap"]["xyz"] == pytest.approx(gap[:, :3].mean(), abs=1e-6)
    assert fit["closed_loop"]["all"]["executed_gap"]["gripper"] == pytest.approx(gap[:, 3].mean(), abs=1e-6)

    data = closed_loop_fit.Acting(run).data  # the demos' actions against the expert on their stored states
    scripted = MetaWorldEnv(env["task"], obs_type="state").expert
    demo = [t for t, ok in enumerate(np.repeat(data.episode_success, data.episode_lengths)) if ok]
    if demo:
        ref = np.mean([np.abs(data.actions[t][:3] - np.clip(scripted.get_action(data.states[t]), -1, 1)[:3])
                       for t in demo])  # fmt: skip
        assert fit["on_demo_states"]["demo_action_gap"]["xyz"] == pytest.approx(ref, abs=1e-5)

    rng = np.random.default_rng(0)
    states, reference, scale = rng.normal(size=(7, 5)), rng.normal(size=(11, 5)), rng.uniform(0.5, 2, size=5)
    brute = [min(np.sqrt((((s - r) / scale) ** 2).sum()) for r in reference) for s in states]
    np.testing.assert_allclose(closed_loop_fit.nearest_distance(states, reference, scale), brute, rtol=1e-9)


def test_act_prior_reuses_the_cells_act_and_every_mode_is_evaluated(main_out, cache):
    """CQN-AS + ACT prior takes the cell's finished ACT as its BC prior (not trained again); --eval_modes
    evaluates the hybrid's final policy in every CQN-AS execution mode, and fills in the ACT's modes (finished
    before, its policy still on disk) through lerobot-eval."""
    from experiments.common.modes import ACT_MODES, CQNAS_MODES

    act_path = next(main_out.glob("runs/state/act/*/seed0.json"))
    act_before = json.loads(act_path.read_text())
    main_comparison.main(
        tiny(main_out, cache, "--pixel_tasks", "none", "--methods", "act", "cqnas_k4_act_prior", "--eval_modes",
             *HALF_UTD, *TINY_ACT)
    )  # fmt: skip
    hybrid = json.loads(next(main_out.glob("runs/state/cqnas_k4_act_prior/*/seed0.json")).read_text())
    assert hybrid["act_success"] == act_before["final_success"]
    assert hybrid["act_train_wall_s"] == act_before["train_wall_s"]  # its training counted, not repeated
    assert hybrid["config"]["policy"]["bc_policy_path"] == act_before["policy_dir"]
    assert hybrid["bc_share"] and all(0.0 <= (x["target"] or 0.0) <= 1.0 for x in hybrid["bc_share"])
    assert set(hybrid["modes"]) == set(CQNAS_MODES)
    assert all(len(m["successes"]) == 1 for m in hybrid["modes"].values())
    act = json.loads(act_path.read_text())
    assert set(act["modes"]) == set(ACT_MODES) and act["final_success"] == act_before["final_success"]


def test_a_longer_budget_starts_from_another_experiments_finished_act(main_out, cache, tmp_path):
    """--act_from: a BC-prior run with twice the online steps starts from the 10-step experiment's finished ACT
    as it is (its own updates, its evaluation), trains no ACT, and pairs with that very ACT; an ACT that is
    not there, or an `act` method beside --act_from, is refused before any work."""
    act_path = next(main_out.glob("runs/state/act/*/seed0.json"))
    act = json.loads(act_path.read_text())
    longer = tmp_path / "longer"

    def argv(*methods, act_from=main_out):
        return tiny(longer, cache, "--pixel_tasks", "none", "--online_steps", "20", "--act_from", str(act_from),
                    "--methods", *methods, *HALF_UTD, *TINY_ACT)  # fmt: skip

    run_counted = common.launch.run_counted

    def no_act_training(tool, *rest, **kwargs):
        assert tool != "lerobot-train", "an ACT was trained: it is the other experiment's"
        return run_counted(tool, *rest, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(common.launch, "run_counted", no_act_training)
        main_comparison.main(argv("cqnas_k4_act_prior"))
    hybrid = json.loads(next(longer.glob("runs/state/cqnas_k4_act_prior/*/seed0.json")).read_text())
    assert hybrid["env_steps"] == 20 and hybrid["updates"] == 5 + 20 // 2
    assert (
        hybrid["act_dir"] == act["run_dir"]
        and hybrid["config"]["policy"]["bc_policy_path"] == act["policy_dir"]
    )
    assert hybrid["act_successes"] == act["final_successes"]
    assert f"--steps={act['updates']} " in hybrid["act_command"]  # 10, where this budget's ACT would get 15
    assert not (longer / "runs" / "state" / "act").exists()
    with pytest.raises(SystemExit, match="drop 'act' from --methods"):
        main_comparison.plan(argv("act", "cqnas_k4_act_prior"))
    with pytest.raises(SystemExit, match="no finished ACT for push-v3 / noisy / seed 0"):
        main_comparison.plan(argv("cqnas_k4_act_prior", act_from=tmp_path / "elsewhere"))
