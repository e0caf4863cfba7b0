"""The online phase of cqnas-train: act in the env (warm-up random actions, then the policy with exploration
noise), store each finished episode (relabelled as a demo when it succeeds), `utd_ratio` updates per env
step, evaluations and checkpoints every `eval_freq` / `save_freq` env steps.

`OnlinePhase` is given everything it uses: the run's counters, envs, actor, online replay and RNG, and the
trainer's steps it calls back (one update, an evaluation, a checkpoint, a stop point). The trainer
(trainer.py) builds it when the phase starts, after any restore, so these are the run's current objects.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from cqnas_lerobot.batch_layout import OBS_STATE
from cqnas_lerobot.train.config import owed_updates, planned_updates
from cqnas_lerobot.train.rollout import EpisodeRecord, rollout_step
from cqnas_lerobot.train.run_log import host_metrics

if TYPE_CHECKING:
    from cqnas_lerobot.data.sampler import EpisodeBuffer
    from cqnas_lerobot.envs.lerobot_envs import OnlineEnvs
    from cqnas_lerobot.policy.bc_prior import BCProposer
    from cqnas_lerobot.train.config import CQNASTrainConfig
    from cqnas_lerobot.train.rollout import Actor
    from cqnas_lerobot.train.run_log import RunLog

log = logging.getLogger("cqnas-train")


@dataclass
class OnlinePhase:
    """`run()` takes the env steps from `state["env_step"]` to `cfg.online_steps`, then the final evaluation
    and checkpoint."""

    cfg: CQNASTrainConfig  # n_envs, seed, online_steps, warmup_steps, utd_ratio, log_freq
    state: dict  # Trainer.state: env steps and episodes advanced here, updates by `update`
    envs: OnlineEnvs  # cfg.n_envs training envs
    actor: Actor
    online: EpisodeBuffer  # the online replay: finished episodes join it
    bc: BCProposer | None  # the policy's BC prior: proposals stored with each episode, its share logged
    rng: np.random.Generator  # the warm-up's random actions
    action_bounds: tuple[np.ndarray, np.ndarray]  # where actions are clipped and warm-up actions drawn
    run_log: RunLog
    update: Callable[[], dict]  # one gradient step; returns its metrics
    evaluate: Callable[..., dict]  # evaluate(phase, final=False) -> the evaluation's row
    eval_and_save_if_due: Callable[[int, str, int], dict | None]  # (env step, phase, end) -> eval row or None
    save: Callable[[], Path]
    stop_point: Callable[[], None]  # where a requested stop is taken (stopping.py)

    def run(self) -> None:
        cfg, s, n = self.cfg, self.state, self.cfg.n_envs
        # A resumed run restarts its envs (an unfinished episode is not in the checkpoint) on fresh seeds.
        obs, _ = self.envs.reset(seed=cfg.seed + 7919 * (s["online_episodes"] + 1))
        self.actor.reset()
        records = [EpisodeRecord() for _ in range(n)]
        bar = tqdm(total=cfg.online_steps, initial=s["env_step"], desc="online", dynamic_ncols=True)
        t0, e0 = time.perf_counter(), s["env_step"]
        offline_updates = self.catch_up()
        last_success = next((e["success_rate"] for e in reversed(s["evals"])), float("nan"))
        while s["env_step"] < cfg.online_steps:
            self.stop_point()  # a stop waits for here: the last step's updates, evaluation and save are done
            obs = self.env_step(obs, records)
            # the count a budget of this many env steps plans (experiments/ size budgets by it)
            s["updates_due"] = planned_updates(offline_updates, s["env_step"], cfg.utd_ratio)
            bar.update(n)
            info = None
            while s["update"] < s["updates_due"]:
                info = self.update()
            if info is not None and (s["update"] % cfg.log_freq == 0 or s["env_step"] >= cfg.online_steps):
                sps = (s["env_step"] - e0) / (time.perf_counter() - t0)
                self.log_metrics(info, sps)
                bar.set_postfix(
                    sps=f"{sps:.1f}", eval_success=f"{last_success:.2f}", episodes=s["online_episodes"]
                )
            for step in range(s["env_step"] - n + 1, s["env_step"] + 1):
                if (row := self.eval_and_save_if_due(step, "online", cfg.online_steps)) is not None:
                    last_success = row["success_rate"]
        bar.close()
        row = self.evaluate("online", final=True)
        row["final"] = True
        self.run_log.evals(s["evals"], s["update"])
        self.save()
        log.info("online phase: success %.2f over %d episodes", row["success_rate"], row["episodes"])

    def catch_up(self) -> int:
        """The updates a checkpoint saved in the middle of a step's updates (an error) says were due, made
        first; returns the offline phase's update count. Updates owed are a function of the env step, not a
        running fraction, so a resumed run (whose checkpoint holds no fraction) makes the same total."""
        s = self.state
        while s["update"] < s.get("updates_due", 0):
            self.update()
        return s["update"] - owed_updates(s["env_step"], self.cfg.utd_ratio)

    def env_step(self, obs: dict, records: list[EpisodeRecord]) -> dict:
        """One step of all envs: act, store the episodes that finished; returns the next observations."""
        s, n = self.state, self.cfg.n_envs
        if self.bc is not None:  # the BC-only warm-up, and the evaluations within it
            self.bc.critic_may_override = s["env_step"] >= self.cfg.bc_only_steps
        batch = self.actor.observe(obs, self.envs.tasks)
        if s["env_step"] < self.cfg.warmup_steps:
            low, high = self.action_bounds
            actions = self.rng.uniform(low, high, (n, len(low))).astype(np.float32)
        else:
            actions = self.actor.act(batch, explore=True)
        actions = np.clip(actions, *self.action_bounds)  # store what the env executes
        # the batch the policy acted on gives the replay frames (one observe per step, not two)
        frames = self.actor.frames(batch)
        obs, finished, done = rollout_step(self.envs, obs, actions, records, self.to_frames, frames)
        for _, record, success in finished:
            store_episode(self.online, self.state, self.bc, record, success)
        if done.any():
            self.actor.reset(done)
        s["env_step"] += n
        return obs

    def to_frames(self, obs: dict) -> dict[str, np.ndarray]:
        """Replay frames of env observations: what the policy sees, at the dataset's size."""
        return self.actor.frames(self.actor.observe(obs, self.envs.tasks))

    def log_metrics(self, info: dict, sps: float) -> None:
        s, info = self.state, host_metrics(info)
        if self.bc is not None:  # acting decisions since the last row that took BC's sequence
            info["bc_share_acting"] = self.bc.pop_share("explore")
        self.run_log.metrics({"phase": "online", "update": s["update"], "env_step": s["env_step"],
                              "env_steps_per_s": sps, "online_episodes": s["online_episodes"],
                              "online_successes": s["online_successes"], **info}, s["update"])  # fmt: skip


def store_episode(
    online: EpisodeBuffer, state: dict, bc: BCProposer | None, record: EpisodeRecord, success: bool
) -> None:
    """A finished online episode joins the online replay; on success it is relabelled as a demo. `state`'s
    episode counters are advanced."""
    frames = {k: np.stack(v) for k, v in record.frames.items()}
    images = {k: v for k, v in frames.items() if k != OBS_STATE}
    side = None
    if bc is not None:  # the prior's cached proposals, once per stored row (frames, then the final one)
        rows = frames if record.final_frame is None else {
            k: np.concatenate([v, np.asarray(record.final_frame[k])[None]]) for k, v in frames.items()
        }  # fmt: skip
        side = bc.side_columns(rows)
    online.append_episode(
        actions=np.stack(record.actions),
        rewards=np.asarray(record.rewards, np.float32),
        states=frames.get(OBS_STATE),
        images=images,
        demo=success,
        # no bootstrap past a termination, a failure's included (a success always ends the episode's task)
        dones=np.eye(len(record), dtype=bool)[-1] & (record.terminated or success),
        episode_index=100_000_000 + state["online_episodes"],
        final_frame=record.final_frame,  # truncated episodes: bootstrap through the time limit
        side=side,
    )
    state["online_episodes"] += 1
    state["online_successes"] += int(success)
