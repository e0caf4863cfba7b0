"""The offline-to-online run of cqnas-train: one `Trainer` holds its parts and its `RunState`; `update()` is one
gradient step, `run_phase()` the loop both phases share (step, log, evaluate and save when due, the final
evaluation and checkpoint), `run()` the whole run (offline phase, online phase, export). An offline step is
one update; an online step is one step of every training env (rollout.py's Collector), its finished episodes
stored (successes relabelled as demos) and the updates it owes. Checkpoints go through a CheckpointStore.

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

from cqnas_lerobot.data.loader import OfflineData, load_dataset, policy_stats
from cqnas_lerobot.envs.lerobot_envs import action_bounds, env_processors, make_online_envs
from cqnas_lerobot.policy import CQNASPolicy
from cqnas_lerobot.policy.bc_prior import NullProposer
from cqnas_lerobot.policy.processor_cqnas import carry_layout_keys
from cqnas_lerobot.run_lock import FolderLock, NoLock
from cqnas_lerobot.train import resume as resuming
from cqnas_lerobot.train import stopping
from cqnas_lerobot.train.checkpoint_store import CheckpointStore
from cqnas_lerobot.train.config import CQNASTrainConfig, owed_updates, planned_updates
from cqnas_lerobot.train.config_file import write_train_config
from cqnas_lerobot.train.evaluate import evaluate
from cqnas_lerobot.train.export import export_policy, push_policy
from cqnas_lerobot.train.preflight import (
    check_action_range,
    check_env,
    check_policy_matches_dataset,
    dataset_features,
    dataset_schema,
)
from cqnas_lerobot.train.replay import ReplayMixer, append_online_episode, empty_like
from cqnas_lerobot.train.rollout import Actor, Collector, EpisodeRecord, observe
from cqnas_lerobot.train.run_log import RunLog, host_metrics
from cqnas_lerobot.train.run_state import RunState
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
    return policy, carry_layout_keys(pre), post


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


def build_replay(cfg: CQNASTrainConfig, data: OfflineData, proposer) -> ReplayMixer:
    """The dataset's episodes as the offline buffer, with the proposer's side columns at every row (a BC
    prior's proposals, computed once), beside an empty online one."""
    pcfg = cfg.policy
    offline = data.to_buffer(pcfg.frame_stack, pcfg.action_sequence, pcfg.horizon)
    t0 = time.perf_counter()
    for name, values in proposer.side_columns(offline.row_frames()).items():
        offline.set_side(name, values)
        log.info("BC prior %s: %s for %d demo frames (%.1f s)", pcfg.bc_policy_path, name, offline.num_frames,
                 time.perf_counter() - t0)  # fmt: skip
    return_gamma = pcfg.gamma if pcfg.calql_weight > 0 else None  # Cal-QL reads the Monte-Carlo returns
    return ReplayMixer(offline, empty_like(offline), cfg.replay_sampling, return_gamma)


class Trainer:
    """Holds the run's parts and state; `update()` is one gradient step, `run()` the whole offline-to-online run."""

    def __init__(self, cfg: CQNASTrainConfig, run_lock: FolderLock | NoLock | None = None):
        self.cfg, self.run_dir, pcfg = cfg, Path(cfg.output_dir), cfg.policy
        self.run_lock = (
            NoLock() if run_lock is None else run_lock
        )  # the run folder's (cli.prepare takes it before building this)
        self.state = RunState.start(cfg.seed)
        self.checkpoints = CheckpointStore(self.run_dir, cfg.keep_checkpoints)
        self.log: RunLog | None = None  # opened by run(), once the restore has succeeded
        self.action_space = None  # the evaluation env's, set by its check (main process with an env)
        self._resumed = None  # (checkpoint, skipped, phases reopened) of resume()
        self.stop_checkpoint: Path | None = None  # saved after a stop or an error (the stop line names it)
        self.collector: Collector | None = None  # the online phase's, once it starts
        self._offline_updates = 0  # the updates before the online phase (the base of the updates owed)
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
        # what fills the replay's side columns and reports the choices: the BC prior, or nothing to propose
        self.proposer = NullProposer() if self.policy.bc is None else self.policy.bc
        self.actor = build_actor(self.policy, self.pre, self.post, self.env_pre, self.env_post, self.data)
        self.model, self.optimizer, self.grad_clip = build_optimizer(self.accelerator, pcfg, self.policy)
        self.data_parallel = self.accelerator.num_processes > 1
        self.replay = build_replay(cfg, self.data, self.proposer)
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
            salt = [self.cfg.seed, rank, self.state.update]
            self.state.rng.bit_generator.state = np.random.default_rng(salt).bit_generator.state
            torch.manual_seed(int(np.random.SeedSequence(salt).generate_state(1)[0]))

    # ------------------------------------------------------------------------------------------ one step
    def update(self) -> dict:
        batch = self.pre(self.replay.sample(self.cfg.batch_size, self.state.rng))  # every layout key carried
        # CQNASPolicy.forward (through DDP: gradients averaged over processes); its metrics stay on the device
        # until a row is logged (host_metrics): no host sync per update
        loss, info = self.model(batch, host_metrics=False)
        self.optimizer.zero_grad(set_to_none=True)
        self.accelerator.backward(loss)
        if self.grad_clip:
            self.accelerator.clip_grad_norm_(self.policy.get_optim_params(), self.grad_clip)
        self.optimizer.step()
        self.policy.update()  # Polyak target critic
        self.state.update += 1
        return {"loss": loss.detach(), **info}

    def online_step(self) -> dict | None:
        """One step of every training env, its finished episodes stored, then the updates it owes; returns
        the last update's metrics (None: no update was owed)."""
        cfg, s = self.cfg, self.state
        # a BC-only warm-up: the prior's first proposal acts (and is evaluated) until bc_only_steps
        self.proposer.critic_may_override = s.env_step >= cfg.bc_only_steps
        for record, success in self.collector.step(random_actions=s.env_step < cfg.warmup_steps):
            self.store_episode(record, success)
        s.env_step += cfg.n_envs
        # the count a budget of this many env steps plans (experiments/ size budgets by it)
        s.updates_due = planned_updates(self._offline_updates, s.env_step, cfg.utd_ratio)
        info = None
        while s.update < s.updates_due:
            info = self.update()
        return info

    def store_episode(self, record: EpisodeRecord, success: bool) -> None:
        """A finished online episode joins the online replay (a success as a demo), with the proposer's side
        columns at its rows (a BC prior's proposals)."""
        s = self.state
        append_online_episode(
            self.replay.online, record, success, s.online_episodes, self.proposer.side_columns
        )
        s.online_episodes += 1
        s.online_successes += int(success)

    # ---------------------------------------------------------------------------------- eval & checkpoint
    def evaluate(self, phase: str, final: bool = False) -> dict:
        cfg, s = self.cfg, self.state
        if not cfg.eval_episodes:  # offline-only run without an env: a row that says so, nothing run
            row = {"phase": phase, "update": s.update, "env_step": s.env_step, "success_rate": None,
                   "episodes": 0}  # fmt: skip
            s.evals.append(row)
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
        row = {"phase": phase, "update": s.update, "env_step": s.env_step, **result}
        row |= self.proposer.choice_metrics("greedy")  # the evaluation's decisions that took BC's sequence
        s.evals.append(row)
        self.log.evals(s.evals, s.update)
        return row

    def save(self) -> Path:
        return self.checkpoints.save(
            self.state, self.policy, self.pre, self.post, self.optimizer, self.replay.online
        )

    def restore(self, checkpoint: Path) -> None:
        """The checkpoint's weights, optimizer, RNGs, run state and online replay, in place."""
        run_state, online = self.checkpoints.load(checkpoint, self.policy, self.optimizer)
        self.state.load_state_dict(run_state)
        self.policy.update_count.fill_(self.state.update)  # the target-update schedule goes on from here
        self.replay.load_online(online)
        self._own_random_streams()

    def resume(self) -> None:
        """Restore the newest checkpoint that loads completely (config.validate checked that one exists and
        fits the budgets, or that a fresh start was asked for). Nothing in the run folder is written before
        the restore has succeeded; the store's `set_aside` and `report_resume` then tidy the folder and logs."""
        chosen, skipped = self.checkpoints.newest_usable()
        if chosen is not None:
            self.restore(chosen)
        # a finished phase whose budget grew runs on (on every process: it changes the state)
        self._resumed = (chosen, skipped, resuming.reopen_phases(self.state, self.cfg))

    def report_resume(self, moved: str) -> None:
        """Main process, once self.log exists: the logs cut back to the checkpoint, and one line saying
        where the run goes on from."""
        (chosen, _, reopened), s = self._resumed, self.state
        dropped = self.log.cut_back(s.update, s.evals)
        if chosen is None:
            log.info(
                "no usable checkpoint in %s: starting from scratch (--allow_fresh_start=true)%s",
                self.run_dir, f"; {moved}" if moved else "",
            )  # fmt: skip
            return
        if moved:
            log.warning("resume: %s", moved)
        log.info(
            "resumed from %s at update %d, env step %d, %d online episodes%s%s",
            chosen, s.update, s.env_step, s.online_episodes,
            f"; dropped {dropped} metrics rows logged after it" if dropped else "",
            f"; extending the finished {' and '.join(reopened)} phase to the new budget" if reopened else "",
        )  # fmt: skip

    def save_after_error(self, exc: BaseException) -> None:
        """The state reached, saved after an exception or a stop (stopping.checkpoint_on_error); the path is
        kept for the stop line (cli.py)."""
        s = self.state
        self.stop_checkpoint = None
        if not self.is_main or (s.update == 0 and s.env_step == 0):
            return
        what = "stop" if isinstance(exc, KeyboardInterrupt) else "error"
        try:
            self.stop_checkpoint = self.save()
        except Exception:  # noqa: BLE001 - the original error is what the user must see
            log.exception("could not save a checkpoint after the %s", what)
            return
        if what == "error":
            log.error(
                "stopped by an error at update %d, env step %d: the state reached is saved in %s (continue it "
                "with --resume=true)", s.update, s.env_step, self.stop_checkpoint,
            )  # fmt: skip

    def stop_point(self) -> None:
        """Where the run may stop (stopping.py): every update owed is done, nothing is half-written. Under
        data parallelism all processes stop at the same update (one stopping alone would hang the others'
        gradient all-reduce)."""
        requested = stopping.stop_requested()
        if self.data_parallel:
            flag = torch.tensor([float(requested)], device=self.device)
            requested = bool(self.accelerator.reduce(flag, reduction="sum").item())
        if requested:
            stopping.raise_stop()

    # ----------------------------------------------------------------------------------------- the run
    def run(self) -> dict:
        cfg = self.cfg
        if cfg.resume:  # first: nothing in the run folder is rewritten until a restore has succeeded
            self.resume()
        if self.is_main:
            moved = self.checkpoints.set_aside(*self._resumed[:2]) if cfg.resume else ""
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

    @checkpoint_on_error
    def offline_phase(self) -> None:
        if not self.state.phase_done("offline"):
            self.run_phase("offline")

    @checkpoint_on_error
    def online_phase(self) -> None:
        cfg, s = self.cfg, self.state
        if cfg.online_steps == 0 or s.phase_done("online"):
            return
        self.envs = self._make_envs(cfg.n_envs)  # the trainer's: finish() closes them
        bounds = action_bounds(self.action_space, self.data.actions)
        self.collector = Collector(self.envs, self.actor, bounds, s.rng)
        # A resumed run restarts its envs (an unfinished episode is not in the checkpoint) on fresh seeds.
        self.collector.reset(seed=cfg.seed + 7919 * (s.online_episodes + 1))
        # The updates a checkpoint saved in the middle of a step's updates (an error) says were due, first.
        # Updates owed are a function of the env step, not a running fraction, so a resumed run (whose
        # checkpoint holds no fraction) makes the same total.
        while s.update < s.updates_due:
            self.update()
        self._offline_updates = s.update - owed_updates(s.env_step, cfg.utd_ratio)
        self.run_phase("online")

    def run_phase(self, phase: str) -> None:
        """The loop of both phases: step until the budget (offline: updates, one per step; online: env steps,
        n_envs per step), log every log_freq updates, evaluate and save when due, then the final evaluation
        and checkpoint. A stop requested in between is taken at the top of a step (stop_point)."""
        cfg, s = self.cfg, self.state
        if phase == "offline":
            end, step, unit = cfg.offline_steps, self.update, "update"
        else:
            end, step, unit = cfg.online_steps, self.online_step, "env_step"
        position = lambda: getattr(s, unit)  # noqa: E731 - where the phase is, in its budget's unit
        if self.is_main:
            self.evaluate_if_skipped(phase, unit, end)
        bar = tqdm(total=end, initial=position(), desc=phase, dynamic_ncols=True, disable=not self.is_main)
        t0, start, last_success = time.perf_counter(), position(), None
        while (reached := position()) < end:
            self.stop_point()  # a stop waits for here: the last step's updates, evaluation and save are done
            info = step()
            bar.update(position() - reached)
            due_log = s.update % cfg.log_freq == 0 or position() >= end
            if self.is_main and info is not None and due_log:
                rate = (position() - start) / (time.perf_counter() - t0)
                info = self.log_metrics(phase, rate, host_metrics(info))
                bar.set_postfix(loss=f"{info['loss']:.3f}", per_s=f"{rate:.1f}", eval_success=last_success,
                                episodes=s.online_episodes)  # fmt: skip
            for counter in range(reached + 1, position() + 1):
                if (row := self.eval_and_save_if_due(counter, phase, end)) is not None:
                    last_success = row["success_rate"]
        bar.close()
        if self.is_main:
            row = self.evaluate(phase, final=True)
            row["final"] = True
            self.log.evals(s.evals, s.update)
            self.save()
            if row["episodes"]:
                log.info(
                    "%s phase: success %.2f over %d episodes", phase, row["success_rate"], row["episodes"]
                )

    def evaluate_if_skipped(self, phase: str, unit: str, end: int) -> None:
        """A run stopped at once between a step and that step's evaluation (a second Ctrl-C, an error) saved
        the step without it: the resumed run makes it first, so the curve has every point asked for. `unit`:
        the RunState counter the phase's budget counts ("update" or "env_step")."""
        every, position = self.cfg.eval_freq, getattr(self.state, unit)
        due = position - position % every if every else 0  # the latest evaluation point reached
        if (
            0 < due
            and position < end
            and not any(e["phase"] == phase and e[unit] >= due for e in self.state.evals)
        ):
            self.evaluate(phase)

    def log_metrics(self, phase: str, rate: float, info: dict) -> dict:
        """One metrics row: the update's metrics and where the run is (offline: updates/s and the samples
        an update sees; online: env steps/s, episodes, and the acting decisions that took BC's sequence)."""
        s = self.state
        if phase == "offline":
            procs = self.accelerator.num_processes  # each samples its own batch (DDP)
            where = {
                "updates_per_s": rate,
                "processes": procs,
                "samples_per_update": procs * 2 * self.cfg.batch_size,
            }
        else:
            where = {"env_step": s.env_step, "env_steps_per_s": rate, "online_episodes": s.online_episodes,
                     "online_successes": s.online_successes}  # fmt: skip
            info |= self.proposer.choice_metrics(
                "explore"
            )  # acting decisions since the last row that took BC's
        self.log.metrics({"phase": phase, "update": s.update, **where, **info}, s.update)
        return info

    def finish(self) -> dict:
        cfg, s = self.cfg, self.state
        final = {e["phase"]: e for e in s.evals if e.get("final")}
        summary = {
            "task": cfg.env.task if cfg.uses_env else None,  # offline-only without an env: none
            "dataset": cfg.dataset.root or cfg.dataset.repo_id,
            "episodes": int(len(self.data.episode_lengths)),
            "demos": int(self.data.episode_success.sum()),
            "offline_steps": cfg.offline_steps,
            "online_steps": s.env_step,
            "updates": s.update,
            "online_episodes": s.online_episodes,
            "online_successes": s.online_successes,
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
