"""Does a policy act like the expert on the states it reaches itself, and not only on the demos' states?
demo_fit.py measures the fit on the demonstrations; this measures it closed-loop. For each run folder (a
cqnas-train run with policy/, a campaign ACT run), the run's evaluation episodes are rolled out again (its
env, the held-out seeds 100000 + i, the policy's own acting: CQN-AS's and ACT's temporal ensembles), and on
every visited state the policy is compared with Meta-World's scripted expert, the policy the noisy demos
were made from (noise-free, so the reference is the same for both policies and every state):

- executed action vs the expert's action, mean |a - a*| (env units) over xyz and, apart, the gripper;
- the policy's fresh first action (no ensemble) vs the expert's, on the visited states and on the successful
  demos' states: the same policy and metric on the demo distribution and on its own;
- how far each visited state is from the nearest successful-demo frame (every dim scaled by the demos'
  std): how far off the demo distribution the policy drives itself.

    .venv/bin/python experiments/closed_loop_fit.py outputs/experiments/campaign_utd1/noisy/runs/state/cqnas_k4/pick-place-v3/seed0 \
        outputs/experiments/campaign/noisy/runs/state/act/pick-place-v3/seed3 --records results/experiments/closed_loop_fit
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from experiments.common.spec import EVAL_SEED
from experiments.demo_fit import ACT_POLICY, _dataset, act_training_data


def expert_gaps(actions: np.ndarray, expert: np.ndarray) -> dict[str, float]:
    """Mean |action - expert action| over steps: xyz (dims 0-2) and gripper (dim 3), env units."""
    gap = np.abs(np.asarray(actions, np.float64) - np.asarray(expert, np.float64))
    return {"xyz": float(gap[:, :3].mean()), "gripper": float(gap[:, 3].mean())}


def nearest_distance(states: np.ndarray, reference: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """[N] Euclidean distance of each state to its nearest reference state, every dim divided by `scale`."""
    import torch

    a, b = (torch.as_tensor(np.asarray(x, np.float64) / scale) for x in (states, reference))
    return torch.cdist(a, b).min(dim=1).values.numpy()


class Acting:
    """A run's policy as it acts (select_action through its processors) and as it predicts (first action of a
    fresh chunk), in env units; ACT also gets the state as observation.environment_state (the campaign's)."""

    def __init__(self, run_dir: Path):
        import torch
        from lerobot.policies.factory import make_pre_post_processors

        torch.set_num_threads(1)
        if (run_dir / ACT_POLICY / "config.json").is_file():
            from lerobot.policies.act.modeling_act import ACTPolicy

            policy_dir, self.copy_env_state = run_dir / ACT_POLICY, True
            record_path = run_dir.with_suffix(".json")  # the campaign's record of the run: task, eval command
            if not record_path.is_file():
                raise SystemExit(f"closed_loop_fit: {record_path} is missing: pass an ACT run folder the campaign "
                                 "wrote (its seed<N>.json beside it names the task and episode length)")  # fmt: skip
            record = json.loads(record_path.read_text())
            length = re.search(r"--env\.episode_length=(\d+)", record["command"])
            self.task, self.episode_length = record["task"], int(length.group(1)) if length else 200
            self.policy = ACTPolicy.from_pretrained(policy_dir).eval()
            self.data = act_training_data(policy_dir)
        elif (run_dir / "policy").is_dir() and (run_dir / "train_config.json").is_file():
            from cqnas_lerobot.policy import CQNASPolicy

            policy_dir, self.copy_env_state = run_dir / "policy", False
            config = json.loads((run_dir / "train_config.json").read_text())
            env_type = config["env"].get("type", "")
            if "metaworld" not in env_type:  # the reference is Meta-World's scripted expert
                raise SystemExit(f"closed_loop_fit: {run_dir} ran on env.type={env_type}, not Meta-World "
                                 "(cqnas_metaworld): there is no scripted expert to compare with")  # fmt: skip
            self.task, self.episode_length = config["env"]["task"], config["env"]["episode_length"]
            self.policy = CQNASPolicy.from_pretrained(policy_dir).eval()
            self.data = _dataset(config["dataset"])
        else:
            raise SystemExit(
                f"closed_loop_fit: {run_dir} is neither a finished cqnas-train run nor an ACT run"
            )
        self.pre, self.post = make_pre_post_processors(self.policy.config, pretrained_path=str(policy_dir))

    def _batch(self, states: np.ndarray) -> dict:
        import torch
        from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

        s = torch.as_tensor(np.asarray(states, np.float32))
        return self.pre({OBS_STATE: s, **({OBS_ENV_STATE: s} if self.copy_env_state else {})})

    def fresh(self, states: np.ndarray) -> np.ndarray:
        """[N, D] the first action of the chunk predicted from each state alone (no history, no ensemble)."""
        import torch

        with torch.no_grad(), torch.random.fork_rng():  # the acting's random tie-breaks stay the evaluation's
            return self.post(self.policy.predict_action_chunk(self._batch(states))[:, 0]).numpy()

    def act(self, state: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            return self.post(self.policy.select_action(self._batch(state[None]))).numpy()[0]


def demo_support(states: np.ndarray, episode: np.ndarray, scale: np.ndarray, quantile: float = 0.99) -> float:
    """How far a state may be from the demos and still count as on them: the `quantile` of every demo frame's
    distance to the nearest frame of the *other* demos (leave one episode out)."""
    out = [nearest_distance(states[episode == e], states[episode != e], scale) for e in np.unique(episode)]
    return float(np.quantile(np.concatenate(out), quantile))


def rollout(acting: Acting, episodes: int) -> tuple[dict[str, np.ndarray], list[dict]]:
    """The run's evaluation episodes (seeds EVAL_SEED + i): per step the state, the expert's action, the fresh
    and the executed action, the step and the episode; per episode success and length."""
    import torch

    from cqnas_lerobot.envs.metaworld_env import MetaWorldEnv

    torch.manual_seed(0)  # as experiments.common.evaluate_exported
    env = MetaWorldEnv(
        acting.task, obs_type="state", state_type="full", max_episode_steps=acting.episode_length
    )
    steps = {k: [] for k in ("state", "expert", "fresh", "executed", "t", "episode")}
    per_episode = []
    for i in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED + i)
        acting.policy.reset()
        success, t, done = False, 0, False
        while not done:
            state = np.asarray(obs["agent_pos"], np.float32)
            fresh = acting.fresh(state[None])[0]  # before act(): the history does not hold this frame yet
            action = acting.act(state)
            for key, value in zip(steps, (state, env.expert_action(), fresh, action, t, i)):
                steps[key].append(value)
            obs, _, terminated, truncated, info = env.step(action)
            success, t, done = success or info["is_success"], t + 1, terminated or truncated
        per_episode.append({"success": bool(success), "length": t})
    env.close()
    return {k: np.stack(v) for k, v in steps.items()}, per_episode


def closed_loop_fit(run_dir: Path, episodes: int = 20) -> dict:
    from cqnas_lerobot.envs.metaworld_env import MetaWorldEnv

    acting = Acting(Path(run_dir))
    data = acting.data
    demo_frames = np.repeat(data.episode_success.astype(bool), data.episode_lengths)
    demo_states = np.asarray(data.states[demo_frames], np.float64)
    demo_episode = np.repeat(np.arange(len(data.episode_lengths)), data.episode_lengths)[demo_frames]
    scale = demo_states.std(0) + 1e-3  # constant dims (unused slots of the 39) count as 1e-3 apart
    support = demo_support(demo_states, demo_episode, scale)
    s, per_episode = rollout(acting, episodes)
    distance = nearest_distance(s["state"], demo_states, scale)
    off = distance > support
    for i, ep in enumerate(per_episode):
        mine = s["episode"] == i
        left = np.flatnonzero(off[mine])
        ep.update(
            executed_gap=expert_gaps(s["executed"][mine], s["expert"][mine]),
            off_demo_fraction=float(off[mine].mean()),
            left_demos_at=int(left[0]) if len(left) else None,
        )
    expert = MetaWorldEnv(acting.task, obs_type="state").expert
    demo_expert = np.stack([expert.get_action(x) for x in demo_states]).clip(-1.0, 1.0)
    ok = np.array([e["success"] for e in per_episode])[s["episode"]]
    parts = {
        "all": np.ones_like(ok),
        "successful": ok,
        "failed": ~ok,
        "on_demo_support": ~off,
        "off_demo_support": off,
    }

    def summary(m):
        return {
            "fresh_gap": expert_gaps(s["fresh"][m], s["expert"][m]),
            "executed_gap": expert_gaps(s["executed"][m], s["expert"][m]),
            "off_demo_fraction": float(off[m].mean()),
            "frames": int(m.sum()),
        }

    by_step = range(int(s["t"].max()) + 1)
    return {
        "run": str(run_dir), "task": acting.task, "episodes": episodes,
        "success_rate": float(np.mean([e["success"] for e in per_episode])), "demo_support": support,
        "on_demo_states": {"fresh_gap": expert_gaps(acting.fresh(demo_states), demo_expert),
                           "demo_action_gap": expert_gaps(data.actions[demo_frames], demo_expert),
                           "frames": int(len(demo_states))},
        "closed_loop": {part: summary(m) for part, m in parts.items() if m.any()},
        "off_demo_fraction_by_step": [float(off[s["t"] == t].mean()) for t in by_step],
        "executed_gap_by_step": [float(np.abs(s["executed"] - s["expert"])[s["t"] == t, :3].mean()) for t in by_step],
        "per_episode": per_episode,
    }  # fmt: skip


def table_row(fit: dict) -> str:
    loop, demo = fit["closed_loop"], fit["on_demo_states"]["fresh_gap"]
    gaps = [f"{loop[k]['fresh_gap']['xyz']:.3f} / {loop[k]['fresh_gap']['gripper']:.3f}" if k in loop else "-"
            for k in ("on_demo_support", "off_demo_support")]  # fmt: skip
    off = " / ".join(
        f"{loop[k]['off_demo_fraction']:.2f}" if k in loop else "-" for k in ("successful", "failed")
    )
    left = sorted(
        e["left_demos_at"] for e in fit["per_episode"] if not e["success"] and e["left_demos_at"] is not None
    )
    return (f"| {fit['run']} | {fit['success_rate']:.2f} | {demo['xyz']:.3f} / {demo['gripper']:.3f} | "
            f"{gaps[0]}, {gaps[1]} | {off} | {left} |")  # fmt: skip


def draw(fits: list[dict], path: Path) -> None:
    """Left: how many of the failed episodes have left the demos' support by each step, per run. Right: each
    run's gap to the expert (fresh action) on the demos' states and, closed loop, on states still on support."""
    from experiments.common.report import figure

    with figure(path, ncols=2) as (fig, (steps, gaps)):
        labels = []
        for i, fit in enumerate(fits):
            act = "act" in Path(fit["run"]).parts
            color, method = ("C0", "ACT") if act else ("C3", "CQN-AS K=4")
            where = Path(fit["run"]).parts  # outputs/experiments/<experiment>/<noise>/runs/...
            labels.append(
                f"{method.split()[0]}\n{where[2].removeprefix('campaign')[1:] if len(where) > 2 else ''}\n{where[-1]}"
            )
            left = [
                e["left_demos_at"]
                for e in fit["per_episode"]
                if not e["success"] and e["left_demos_at"] is not None
            ]
            t = np.arange(len(fit["off_demo_fraction_by_step"]))
            new = method not in [h.get_label() for h in steps.lines]
            steps.step(t, [(np.array(left) <= x).sum() for x in t], where="post", color=color, alpha=0.7,
                       label=method if new else None)  # fmt: skip
            loop, demo = (
                fit["closed_loop"]["on_demo_support"]["fresh_gap"],
                fit["on_demo_states"]["fresh_gap"],
            )
            for key, marker in (("xyz", "o"), ("gripper", "s")):
                gaps.scatter(i, demo[key], color=color, marker=marker, facecolors="none")
                gaps.scatter(i, loop[key], color=color, marker=marker, label=key if i == 0 else None)
        steps.set(xlabel="env step", ylabel=f"failed episodes off the demos' support (of {fits[0]['episodes']})",
                  title=fits[0]["task"])  # fmt: skip
        steps.legend()
        gaps.set(
            ylabel="|fresh action - expert|", title="hollow: demos' states; filled: closed loop, on support"
        )
        gaps.set_xticks(range(len(fits)), labels, fontsize=7)
        gaps.legend()


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "runs",
        nargs="+",
        type=Path,
        help="cqnas-train run folders (with policy/), ACT run folders, or records",
    )
    p.add_argument("--figure", type=Path, default=None, help="draw the runs here (.png)")
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes (seeds 100000 + i)")
    p.add_argument("--records", type=Path, default=None, help="write one JSON per run here")
    args = p.parse_args(argv)
    fits = []
    print("| run | success | successful demos' states: fresh action - expert, xyz / gripper | closed loop: the same, "
          "on / off the demos' support | closed-loop steps off the demos' support: successful / failed episodes "
          "| failed episodes leave the support at step |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- |")
    for run in args.runs:
        is_record = run.suffix == ".json"  # a record written by an earlier --records: table and figure only
        fit = json.loads(run.read_text()) if is_record else closed_loop_fit(run, args.episodes)
        fits.append(fit)
        if args.records is not None and not is_record:
            from experiments.common.files import write_json

            name = str(run).removeprefix("outputs/experiments/").replace("/", "_")
            write_json(args.records / f"{name}.json", fit)
        print(table_row(fit), flush=True)
    if args.figure is not None:
        draw(fits, args.figure)
        print(f"figure: {args.figure}")
    return fits


if __name__ == "__main__":
    main()
