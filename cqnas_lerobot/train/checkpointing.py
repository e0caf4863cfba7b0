"""Trainer's checkpoints: save, restore, resume, the save after an error or a stop, and the points where a
run may stop. A mixin of Trainer (cqnas_lerobot/train/trainer.py), whose state it writes and reads;
the files are checkpoint.py's, the stop signals stopping.py's."""

from __future__ import annotations

import logging
from pathlib import Path

import torch
from safetensors.torch import load_file

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import resume as resuming
from cqnas_lerobot.train import stopping
from cqnas_lerobot.train.replay import buffer_arrays, buffer_from_arrays

log = logging.getLogger("cqnas-train")


class Checkpointing:
    """save() / restore() of the whole training state; resume() picks what to restore."""

    def save(self) -> Path:
        s = self.state
        tag = f"{s['update']:07d}_{s['env_step']:07d}"
        folder = self.run_dir / "checkpoints" / tag
        # Nothing trained since this checkpoint was written or restored: it already is the state (a save
        # now would only add the RNG draws of setting up envs, which a resume from it makes again).
        if self._checkpoint_tag == tag and folder.is_dir():
            return folder
        path = ckpt.save_checkpoint(
            self.run_dir, tag, self.policy, self.pre, self.post, self.optimizer, s, self.rng,
            buffer_arrays(self.replay.online), keep=self.cfg.keep_checkpoints,
        )  # fmt: skip
        self._checkpoint_tag = tag
        return path

    def restore(self, checkpoint: Path) -> None:
        weights = load_file(checkpoint / ckpt.PRETRAINED_DIR / "model.safetensors")
        missing, unexpected = self.policy.load_state_dict(weights, strict=False)
        missing = [k for k in missing if k != "update_count"]  # checkpoints from before it was saved
        if missing or unexpected:
            raise UserError(
                f"checkpoint {checkpoint} does not fit this policy (missing {missing[:4]}, unexpected "
                f"{unexpected[:4]}): resume with the policy settings of {self.run_dir}/train_config.json"
            )
        state, np_rng_state, arrays = ckpt.load_training_state(checkpoint, self.optimizer)
        self.rng.bit_generator.state = np_rng_state
        self.state = state
        # the target-update schedule (hard copies every N updates) goes on from here
        self.policy.update_count.fill_(self.state["update"])
        self.replay.online = buffer_from_arrays(self.replay.offline, arrays)
        self.replay.buffers = (self.replay.offline, self.replay.online)
        self._own_random_streams()
        self._checkpoint_tag = checkpoint.name

    def resume(self) -> None:
        """Restore the newest checkpoint that loads completely (config.validate checked that one exists and
        fits the budgets, or that a fresh start was asked for). Nothing in the run folder is written before
        the restore has succeeded; `set_aside` and `report_resume` then tidy the folder and the logs."""
        chosen, skipped = ckpt.newest_usable(self.run_dir)
        if chosen is not None and ckpt.is_legacy(chosen):
            raise UserError(ckpt.legacy_refusal(chosen))
        if chosen is not None:
            self.restore(chosen)
        # a finished phase whose budget grew runs on (on every process: it changes the state)
        self._resumed = (chosen, skipped, resuming.reopen_phases(self.state, self.cfg))

    def set_aside(self) -> str:
        """Main process, after the restore, before anything is written: the checkpoints that did not load
        go to damaged_checkpoints/; on a fresh start, the earlier run's files to before_fresh_start_<time>/
        (deleted: never). Returns what was moved, for the resume's log line."""
        chosen, skipped, _ = self._resumed
        if chosen is not None:
            aside = resuming.move_damaged_aside(self.run_dir, skipped, chosen)
            return f"skipped {resuming.skipped_text(skipped)}; moved to {aside}" if skipped else ""
        if moved := resuming.move_earlier_run_aside(self.run_dir):
            aside, names = moved
            return f"the earlier run's {', '.join(names)} moved to {aside}"
        return ""

    def report_resume(self, moved: str) -> None:
        """Main process, once self.log exists: the logs cut back to the checkpoint, and one line saying
        where the run goes on from."""
        (chosen, _, reopened), s = self._resumed, self.state
        dropped = self.log.cut_back(s["update"], s["evals"])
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
            chosen, s["update"], s["env_step"], s["online_episodes"],
            f"; dropped {dropped} metrics rows logged after it" if dropped else "",
            f"; extending the finished {' and '.join(reopened)} phase to the new budget" if reopened else "",
        )  # fmt: skip

    def save_after_error(self, exc: BaseException) -> None:
        """The state reached, saved after an exception or a stop (stopping.checkpoint_on_error); the path is
        kept for the stop line (cli.py)."""
        s = self.state
        self.stop_checkpoint = None
        if not self.is_main or (s["update"] == 0 and s["env_step"] == 0):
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
                "with --resume=true)", s["update"], s["env_step"], self.stop_checkpoint,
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
