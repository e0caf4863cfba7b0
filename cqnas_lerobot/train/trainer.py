"""The offline-to-online run of cqnas-train: one `Trainer` holds its state; `update()` is one gradient step,
`run()` the whole run (offline phase, online phase, export). The online phase's loop (acting, storing and
relabelling episodes) is online_phase.py's OnlinePhase, built from the trainer's parts when the phase starts.

Data path: LeRobot dataset -> EpisodeBuffer (+ online EpisodeBuffer) -> ReplayMixer (256 all + 256 demo)
-> preprocessor (normalise) -> CQNASPolicy.forward -> AdamW -> policy.update() (target critic).
Acting: env obs -> preprocess_observation -> preprocessor -> select_action (temporal ensemble, noise)
-> postprocessor (un-scale) -> env.

Several GPUs, as lerobot-train does it: `accelerate launch --multi_gpu --num_processes=N $(which cqnas-train) ...`.
The offline phase is data-parallel (DDP: every process samples its own batch, gradients are averaged, so the
effective batch is N x batch_size); evaluation, checkpoints and logs come from the main process only. The
online phase is one actor loop (its envs are the parallel part, `--n_envs`, `--async_envs`), so it runs on the
main process and the others stop after the offline checkpoint.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import draccus
import numpy as np
import torch
from accelerate import Accelerator
from accelerate.utils import DistributedDataParallelKwargs
from lerobot.policies.factory import make_pre_post_processors
from lerobot.utils.utils import init_logging
from tqdm import tqdm

from cqnas_lerobot.batch_layout import CARRIED_KEYS
from cqnas_lerobot.data.loader import OfflineData, load_dataset, policy_stats
from cqnas_lerobot.envs.lerobot_envs import action_bounds, env_processors, make_online_envs
from cqnas_lerobot.policy import CQNASPolicy
from cqnas_lerobot.run_lock import FolderLock, NoLock
from cqnas_lerobot.train.checkpointing import Checkpointing
from cqnas_lerobot.train.config import CQNASTrainConfig
from cqnas_lerobot.train.config_file import write_train_config
from cqnas_lerobot.train.evaluate import evaluate
from cqnas_lerobot.train.export import export_policy, push_policy
from cqnas_lerobot.train.online_phase import OnlinePhase
from cqnas_lerobot.train.preflight import (
    check_action_range,
    check_env,
    check_policy_matches_dataset,
    dataset_features,
    dataset_schema,
)
from cqnas_lerobot.train.replay import ReplayMixer, empty_like
from cqnas_lerobot.train.rollout import Actor, observe
from cqnas_lerobot.train.run_log import RunLog, host_metrics
from cqnas_lerobot.train.stopping import checkpoint_on_error, children_ignore_ctrl_c

log = logging.getLogger("cqnas-train")


LABEL_FIELDS = "success_from success_threshold reward_from success_key reward_key require_demos".split()


def copy_label_rule(dataset_cfg, policy_cfg) -> None:
    """The exported policy records how its data was labelled (the same fields label lerobot-train batches)."""
    for name in LABEL_FIELDS:
        setattr(policy_cfg, name, getattr(dataset_cfg, name))
    policy_cfg.success_episodes = list(dataset_cfg.success_episodes)


def build_accelerator(cpu: bool) -> Accelerator:
    """As lerobot-train: accelerate picks the device (cuda:<local rank> under a multi-GPU launch), CPU when
    the policy asks for it; unused parameters are allowed (e.g. no demo in a batch). The policy runs its own
    bf16 autocast (policy.use_bf16_autocast), so accelerate's mixed precision stays off."""
    accelerator = Accelerator(
        step_scheduler_with_optimizer=False,
        kwargs_handlers=[DistributedDataParallelKwargs(find_unused_parameters=True)],
        cpu=cpu,
    )
    init_logging(accelerator=accelerator)  # INFO on the main process's console (lerobot-train's setup)
    return accelerator


def build_policy(pcfg, data: OfflineData, device: torch.device) -> tuple[CQNASPolicy, object, object]:
    """The policy (on `device`, in training mode) and its pre/post-processors, which own normalisation (and
    the action margin), as under lerobot-train: from --policy.path, else new with the dataset's stats."""
    stats = policy_stats(data, action_margin=0.0)
    if pcfg.pretrained_path:
        policy = CQNASPolicy.from_pretrained(pcfg.pretrained_path, config=pcfg)
        pre, post = make_pre_post_processors(pcfg, pretrained_path=str(pcfg.pretrained_path))
    else:
        policy = CQNASPolicy(pcfg, dataset_stats=stats)
        pre, post = make_pre_post_processors(pcfg, dataset_stats=stats)
    policy.to(device).train()
    return policy, pre, post


def build_actor(policy: CQNASPolicy, pre, post, env_pre, env_post, data: OfflineData) -> Actor:
    """The acting path (rollout.py); the replay stores env frames at the dataset's size."""
    frame_shapes, _ = dataset_features(data)
    shapes = {k: tuple(f.shape) for k, f in frame_shapes.items()}
    return Actor(policy, pre, post, env_pre, env_post, shapes)


def build_optimizer(accelerator: Accelerator, pcfg, policy: CQNASPolicy):
    """(model, optimizer, grad_clip): `model` is what the update calls, the DDP wrapper in a multi-process
    offline phase, else the policy."""
    preset = pcfg.get_optimizer_preset()
    model, optimizer = accelerator.prepare(policy, preset.build(policy.get_optim_params()))
    return model, optimizer, preset.grad_clip_norm


def build_replay(cfg: CQNASTrainConfig, data: OfflineData, policy: CQNASPolicy) -> ReplayMixer:
    """The dataset's episodes as the offline buffer, beside an empty online one."""
    pcfg = cfg.policy
    offline = data.to_buffer(pcfg.frame_stack, pcfg.action_sequence, pcfg.horizon)
    if policy.bc is not None:  # the BC prior's proposals at every demo frame, computed once
        t0 = time.perf_counter()
        for name, values in policy.bc.side_columns(offline.row_frames()).items():
            offline.set_side(name, values)
        log.info("BC prior %s: proposals for %d demo frames (%.1f s)", pcfg.bc_policy_path,
                 offline.num_frames, time.perf_counter() - t0)  # fmt: skip
    return ReplayMixer(offline, empty_like(offline), cfg.replay_sampling)


class Trainer(Checkpointing):
    """Holds the run's state; `update()` is one gradient step, `run()` the whole offline-to-online run."""

    def __init__(self, cfg: CQNASTrainConfig, run_lock: FolderLock | NoLock | None = None):
        self.cfg, self.run_dir, pcfg = cfg, Path(cfg.output_dir), cfg.policy
        self.run_lock = (
            NoLock() if run_lock is None else run_lock
        )  # the run folder's (cli.prepare takes it before building this)
        self.log: RunLog | None = None  # opened by run(), once the restore has succeeded
        self.action_space = None  # the evaluation env's, set by its check (main process with an env)
        self._resumed = None  # (checkpoint, skipped, phases reopened) of resume()
        self._checkpoint_tag: str | None = None  # the checkpoint that holds the current state
        self.stop_checkpoint: Path | None = None  # saved after a stop or an error (the stop line names it)
        # Built in dependency order. The accelerator first: it says the device and which process is the main
        # one (the only one that opens an env). The env's processors before the dataset: its checks reset the
        # evaluation env through them. The dataset before the policy: its features and stats shape it. The
        # policy before the optimizer (its parameters) and the replay (the BC prior's proposals).
        self.accelerator = build_accelerator(cpu=pcfg.device == "cpu")
        self.is_main, self.device = self.accelerator.is_main_process, self.accelerator.device
        # The env's processors and episode rules are lerobot-eval's, whatever --env.type (lerobot_envs.py).
        self.env_pre, self.env_post = env_processors(cfg.env, pcfg)
        self.envs = self.eval_envs = None
        self.data = self._build_dataset()
        self.policy, self.pre, self.post = build_policy(pcfg, self.data, self.device)
        self.actor = build_actor(self.policy, self.pre, self.post, self.env_pre, self.env_post, self.data)
        self.model, self.optimizer, self.grad_clip = build_optimizer(self.accelerator, pcfg, self.policy)
        self.data_parallel = self.accelerator.num_processes > 1
        self.replay = build_replay(cfg, self.data, self.policy)
        self.rng = np.random.default_rng(cfg.seed)
        self.state = {"update": 0, "env_step": 0, "online_episodes": 0, "online_successes": 0, "evals": []}
        self._own_random_streams()

    def _build_dataset(self) -> OfflineData:
        """The dataset, checked against the policy and the env: from its metadata before a frame is decoded
        where the metadata says the features, else once loaded. The policy's features and label rule are
        filled in from it."""
        cfg, pcfg = self.cfg, self.cfg.policy
        if (schema := dataset_schema(cfg.dataset)) is not None:
            self.check_features(*schema)
        with self.accelerator.main_process_first():  # a hub dataset is downloaded once, then read by all
            data = load_dataset(cfg.dataset)
        if schema is None:
            self.check_features(*dataset_features(data), data)
        if not pcfg.input_features:
            pcfg.input_features, pcfg.output_features = dataset_features(data)
        copy_label_rule(cfg.dataset, pcfg)
        return data

    def _make_envs(self, n_envs: int):
        cfg = self.cfg
        sparse = cfg.dataset.reward_from != "column"  # the online reward is labelled as the dataset's
        with children_ignore_ctrl_c():  # a stop is the main process's to take (stopping.py)
            return make_online_envs(cfg.env, n_envs, cfg.async_envs, cfg.max_episode_steps, sparse)

    def check_features(self, inputs: dict, outputs: dict, data: OfflineData | None = None) -> None:
        """Dataset vs policy (its config), then vs one real reset of the evaluation env (kept for the
        evaluations): each mismatch is refused with one line naming both shapes and the flag. `data`: the
        loaded dataset, whose actions are checked against the env's range (None: from the metadata only)."""
        cfg, t0 = self.cfg, time.perf_counter()
        if cfg.policy.input_features:
            check_policy_matches_dataset(cfg.policy, inputs, outputs)
        if not self.is_main or not cfg.uses_env:  # only the main process acts in an env (if there is one)
            return
        make = lambda: self._make_envs(cfg.eval_n_envs)  # noqa: E731
        see = lambda obs, tasks: observe(obs, tasks, self.env_pre)  # noqa: E731
        self.eval_envs = check_env(cfg.env, make, see, cfg.eval_seed, inputs, outputs)
        self.action_space = self.eval_envs.single_action_space
        check_action_range(cfg.dataset, cfg.env, self.eval_envs, data)
        log.info("dataset, policy and env agree on keys and shapes (%.1f s)", time.perf_counter() - t0)

    def _own_random_streams(self) -> None:
        """Each process draws its own batches and augmentations; process 0 keeps the single-process streams
        (and, after a resume, the checkpoint's)."""
        if rank := self.accelerator.process_index:
            salt = [self.cfg.seed, rank, self.state["update"]]
            self.rng = np.random.default_rng(salt)
            torch.manual_seed(int(np.random.SeedSequence(salt).generate_state(1)[0]))

    # ------------------------------------------------------------------------------------------ one step
    def update(self) -> dict:
        raw = self.replay.sample(self.cfg.batch_size, self.rng)
        batch = self.pre(raw)  # LeRobot's converters drop the layout's other keys: carried around them
        batch.update({k: raw[k].to(self.device) for k in CARRIED_KEYS if k in raw})
        # CQNASPolicy.forward (through DDP: gradients averaged over processes); its metrics stay on the device
        # until a row is logged (host_metrics): no host sync per update
        loss, info = self.model(batch, host_metrics=False)
        self.optimizer.zero_grad(set_to_none=True)
        self.accelerator.backward(loss)
        if self.grad_clip:
            self.accelerator.clip_grad_norm_(self.policy.get_optim_params(), self.grad_clip)
        self.optimizer.step()
        self.policy.update()  # Polyak target critic
        self.state["update"] += 1
        return {"loss": loss.detach(), **info}

    # ---------------------------------------------------------------------------------- eval & checkpoint
    def evaluate(self, phase: str, final: bool = False) -> dict:
        cfg = self.cfg
        if not cfg.eval_episodes:  # offline-only run without an env: a row that says so, nothing run
            row = {"phase": phase, "update": self.state["update"], "env_step": self.state["env_step"],
                   "success_rate": None, "episodes": 0}  # fmt: skip
            self.state["evals"].append(row)
            return row
        if self.eval_envs is None:
            self.eval_envs = self._make_envs(cfg.eval_n_envs)
        self.policy.eval()
        video = self.run_dir / "videos" / f"{phase}_final.mp4" if final and cfg.video_episodes else None
        acting = self.policy.acting_state()
        # Its own torch RNG (the greedy tie-break draws from it): reproducible, and training's stream is kept.
        with torch.random.fork_rng():
            torch.manual_seed(cfg.eval_seed)
            result = evaluate(
                self.actor, self.eval_envs, cfg.eval_episodes, cfg.eval_seed, video, cfg.video_episodes, 30
            )
        self.policy.train()
        self.policy.restore_acting_state(acting)  # the online episodes that the evaluation interrupted go on
        row = {"phase": phase, "update": self.state["update"], "env_step": self.state["env_step"], **result}
        if self.policy.bc is not None:
            row["bc_share"] = self.policy.bc.pop_share("greedy")  # the evaluation's decisions that took BC's
        self.state["evals"].append(row)
        self.log.evals(self.state["evals"], self.state["update"])
        return row

    # ----------------------------------------------------------------------------------------- the run
    def run(self) -> dict:
        cfg = self.cfg
        if cfg.resume:  # first: nothing in the run folder is rewritten until a restore has succeeded
            self.resume()
        if self.is_main:
            moved = self.set_aside() if cfg.resume else ""
            self.run_dir.mkdir(parents=True, exist_ok=True)
            # a resume's config is staged until its first checkpoint is saved (config_file.py)
            write_train_config(self.run_dir, cfg, resume=cfg.resume)
            self.log = RunLog(
                self.run_dir, draccus.encode(cfg), cfg.tensorboard, cfg.wandb, cfg.wandb_project
            )
            if cfg.resume:
                self.report_resume(moved)
        self.accelerator.wait_for_everyone()  # the run folder is set up before any process trains
        self.offline_phase()
        if self.data_parallel:
            self.check_replicas_equal()
            if not self.is_main:
                return {}
            # one actor loop from here: plain updates, no all-reduce
            self.model, self.data_parallel = self.policy, False
        self.online_phase()
        return self.finish()

    def check_replicas_equal(self) -> None:
        """After the data-parallel phase every process must hold the same weights (DDP averages the gradients
        and starts from process 0's weights); a difference means a process trained on its own."""
        flat = torch.cat([p.detach().flatten().double() for p in self.policy.get_optim_params()])
        sums = self.accelerator.gather(torch.stack([flat.sum(), flat.square().sum()]).to(self.device)[None])
        if not torch.equal(sums, sums[:1].expand_as(sums)):
            raise RuntimeError(f"the {len(sums)} processes ended the offline phase with different weights")
        if self.is_main:
            log.info("offline phase: %d processes, weights identical on all", len(sums))

    def eval_and_save_if_due(self, counter: int, phase: str, end: int) -> dict | None:
        """Periodic evaluation (its row is returned) and checkpoint; at the phase end the final ones run
        instead."""
        cfg, row = self.cfg, None
        if counter >= end:
            return None
        due_eval = bool(cfg.eval_freq) and counter % cfg.eval_freq == 0
        due_save = bool(cfg.save_freq) and counter % cfg.save_freq == 0
        if self.is_main:
            if due_eval:
                row = self.evaluate(phase)
            if due_save:
                self.save()
        if (due_eval or due_save) and self.data_parallel:
            self.accelerator.wait_for_everyone()  # the other processes wait for the main one's eval/save
        return row

    def _phase_done(self, phase: str) -> bool:
        return any(e["phase"] == phase and e.get("final") for e in self.state["evals"])

    @checkpoint_on_error
    def offline_phase(self) -> None:
        cfg, s = self.cfg, self.state
        if not self._phase_done("offline"):
            bar = tqdm(total=cfg.offline_steps, initial=s["update"], desc="offline", dynamic_ncols=True,
                       disable=not self.is_main)  # fmt: skip
            t0, n0 = time.perf_counter(), s["update"]
            while s["update"] < cfg.offline_steps:
                self.stop_point()
                info = self.update()
                bar.update(1)
                if self.is_main and (s["update"] % cfg.log_freq == 0 or s["update"] == cfg.offline_steps):
                    info = host_metrics(info)
                    ups = (s["update"] - n0) / (time.perf_counter() - t0)
                    procs = self.accelerator.num_processes  # each samples its own batch (DDP)
                    self.log.metrics({"phase": "offline", "update": s["update"], "updates_per_s": ups,
                                      "processes": procs, "samples_per_update": procs * 2 * cfg.batch_size,
                                      **info}, s["update"])  # fmt: skip
                    bar.set_postfix(loss=f"{info['loss']:.3f}", ups=f"{ups:.1f}")
                self.eval_and_save_if_due(s["update"], "offline", cfg.offline_steps)
            bar.close()
            if self.is_main:
                row = self.evaluate("offline", final=True)
                row["final"] = True
                self.log.evals(s["evals"], s["update"])
                self.save()
                if row["episodes"]:
                    log.info(
                        "offline phase: success %.2f over %d episodes", row["success_rate"], row["episodes"]
                    )

    @checkpoint_on_error
    def online_phase(self) -> None:
        cfg = self.cfg
        if cfg.online_steps == 0 or self._phase_done("online"):
            return
        self.envs = self._make_envs(cfg.n_envs)  # the trainer's: finish() closes them
        OnlinePhase(
            cfg=cfg, state=self.state, envs=self.envs, actor=self.actor, online=self.replay.online,
            bc=self.policy.bc, rng=self.rng, action_bounds=action_bounds(self.action_space, self.data.actions),
            run_log=self.log, update=self.update, evaluate=self.evaluate,
            eval_and_save_if_due=self.eval_and_save_if_due, save=self.save, stop_point=self.stop_point,
        ).run()  # fmt: skip

    def finish(self) -> dict:
        cfg, s = self.cfg, self.state
        final = {e["phase"]: e for e in s["evals"] if e.get("final")}
        summary = {
            "task": cfg.env.task if cfg.uses_env else None,  # offline-only without an env: none
            "dataset": cfg.dataset.root or cfg.dataset.repo_id,
            "episodes": int(len(self.data.episode_lengths)),
            "demos": int(self.data.episode_success.sum()),
            "offline_steps": cfg.offline_steps,
            "online_steps": s["env_step"],
            "updates": s["update"],
            "online_episodes": s["online_episodes"],
            "online_successes": s["online_successes"],
            "K": cfg.policy.action_sequence,
            "L": cfg.policy.levels,
            "B": cfg.policy.bins,
            "offline_success": final.get("offline", {}).get("success_rate"),
            "final_success": (final.get("online") or final.get("offline", {})).get("success_rate"),
            "eval_episodes": cfg.eval_episodes,
            "eval_seed": cfg.eval_seed,
        }
        self.policy.eval()
        export = export_policy(self.run_dir / "policy", self.policy, self.pre, self.post, cfg, summary)
        summary["policy_dir"] = str(export)
        summary["learning_curve"] = str(self.run_dir / "learning_curve.png")
        videos = sorted((self.run_dir / "videos").glob("*.mp4")) if (self.run_dir / "videos").exists() else []
        summary["videos"] = [str(v) for v in videos]
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        for envs in (self.envs, self.eval_envs):
            if envs is not None:
                envs.close()
        self.log.close()
        if cfg.policy.push_to_hub:
            summary["hub_url"] = push_policy(export, cfg.policy.repo_id, cfg.policy.private)
        return summary
