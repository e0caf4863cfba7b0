"""The online phase of cqnas-train: act in the env (warm-up random actions, then the policy with exploration
noise), store each finished episode (relabelled as a demo when it succeeds), `utd_ratio` updates per env
step, evaluations every `eval_freq` env steps. A mixin of Trainer (cqnas_lerobot/train/trainer.py), whose
state it reads and advances."""

from __future__ import annotations

import logging
import time

import numpy as np
from tqdm import tqdm

from cqnas_lerobot.batch_layout import OBS_STATE
from cqnas_lerobot.train.config import owed_updates
from cqnas_lerobot.train.rollout import EpisodeRecord, rollout_step
from cqnas_lerobot.train.stopping import checkpoint_on_error

log = logging.getLogger("cqnas-train")


class OnlinePhase:
    """Trainer's online phase; it drives Trainer's envs, actor, replay, update() and evaluate()."""

    @checkpoint_on_error
    def online_phase(self) -> None:
        cfg, s = self.cfg, self.state
        if cfg.online_steps == 0 or self._phase_done("online"):
            return
        n = cfg.n_envs
        self.envs = self._make_envs(n)
        # A resumed run restarts its envs (an unfinished episode is not in the checkpoint) on fresh seeds.
        obs, _ = self.envs.reset(seed=cfg.seed + 7919 * (s["online_episodes"] + 1))
        self.actor.reset()
        records = [EpisodeRecord() for _ in range(n)]
        bar = tqdm(total=cfg.online_steps, initial=s["env_step"], desc="online", dynamic_ncols=True)
        t0, e0 = time.perf_counter(), s["env_step"]
        # updates owed are a function of the env step, not a running fraction: a resumed run (whose
        # checkpoint holds no fraction) makes the same total, offline + int(env_step x utd_ratio). A checkpoint
        # saved in the middle of a step's updates (an error) says how many were due: made first.
        while s["update"] < s.get("updates_due", 0):
            self.update()
        base = s["update"] - owed_updates(s["env_step"], cfg.utd_ratio)
        last_success = next((e["success_rate"] for e in reversed(s["evals"])), float("nan"))
        while s["env_step"] < cfg.online_steps:
            self.stop_point()  # a stop waits for here: the last step's updates, evaluation and save are done
            batch = self.actor.observe(obs, self.envs.tasks)
            if s["env_step"] < cfg.warmup_steps:
                actions = self.random_actions(n)
            else:
                actions = self.actor.act(batch, explore=True)
            actions = np.clip(actions, *self.action_bounds)  # store what the env executes
            # the batch the policy acted on gives the replay frames (one observe per step, not two)
            frames = self.actor.frames(batch)
            obs, finished, done = rollout_step(self.envs, obs, actions, records, self.to_frames, frames)
            for _, record, success in finished:
                self.store_episode(record, success)
            if done.any():
                self.actor.reset(done)
            s["env_step"] += n
            s["updates_due"] = base + owed_updates(s["env_step"], cfg.utd_ratio)
            bar.update(n)
            info = None
            while s["update"] < s["updates_due"]:
                info = self.update()
            if info is not None and (s["update"] % cfg.log_freq == 0 or s["env_step"] >= cfg.online_steps):
                sps = (s["env_step"] - e0) / (time.perf_counter() - t0)
                if self.policy.bc is not None:  # acting decisions since the last row that took BC's sequence
                    info["bc_share_acting"] = self.policy.bc.pop_share("explore")
                self.log.metrics({"phase": "online", "update": s["update"], "env_step": s["env_step"],
                                  "env_steps_per_s": sps, "online_episodes": s["online_episodes"],
                                  "online_successes": s["online_successes"], **info}, s["update"])  # fmt: skip
                bar.set_postfix(
                    sps=f"{sps:.1f}", eval_success=f"{last_success:.2f}", episodes=s["online_episodes"]
                )
            for step in range(s["env_step"] - n + 1, s["env_step"] + 1):
                if (row := self._maybe(step, "online", cfg.online_steps)) is not None:
                    last_success = row["success_rate"]
        bar.close()
        row = self.evaluate("online", final=True)
        row["final"] = True
        self.log.evals(s["evals"], s["update"])
        self.save()
        log.info("online phase: success %.2f over %d episodes", row["success_rate"], row["episodes"])

    def store_episode(self, record: EpisodeRecord, success: bool) -> None:
        """A finished online episode joins the replay; on success it is relabelled as a demo."""
        frames = {k: np.stack(v) for k, v in record.frames.items()}
        images = {k: v for k, v in frames.items() if k != OBS_STATE}
        s = self.state
        proposals = None
        if self.policy.bc is not None:  # once per stored row (frames, then the final observation)
            rows = frames if record.final_frame is None else {
                k: np.concatenate([v, np.asarray(record.final_frame[k])[None]]) for k, v in frames.items()
            }  # fmt: skip
            proposals = self.policy.bc.raw_proposals(rows).numpy()
        self.replay.online.append_episode(
            actions=np.stack(record.actions),
            rewards=np.asarray(record.rewards, np.float32),
            states=frames.get(OBS_STATE),
            images=images,
            demo=success,
            dones=np.eye(len(record), dtype=bool)[-1] & success,
            episode_index=100_000_000 + s["online_episodes"],
            final_frame=record.final_frame,  # truncated episodes: bootstrap through the time limit
            proposals=proposals,
        )
        s["online_episodes"] += 1
        s["online_successes"] += int(success)
