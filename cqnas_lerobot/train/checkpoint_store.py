"""The run's checkpoint store: save the run, find the newest checkpoint that loads, load it back, and move
aside what a resumed run must not mix with its own files (checkpoints that did not load; an earlier run's
files on a fresh start). The file format is checkpoint.py's, the run folder's rules resume.py's."""

from __future__ import annotations

from pathlib import Path

from safetensors.torch import load_file

from cqnas_lerobot.cli_errors import UserError
from cqnas_lerobot.train import checkpoint as ckpt
from cqnas_lerobot.train import resume as resuming
from cqnas_lerobot.train.replay import buffer_arrays
from cqnas_lerobot.train.run_state import RunState


class CheckpointStore:
    def __init__(self, run_dir: Path, keep: int):
        self.run_dir, self.keep = Path(run_dir), keep  # keep: the newest `keep` checkpoints stay (0: all)
        self.current: str | None = None  # the checkpoint that holds the trainer's state (saved or loaded)

    def save(self, state: RunState, policy, preprocessor, postprocessor, optimizer, online) -> Path:
        """Weights, processors, optimizer, RNGs, the run state and the online replay `online`, as one
        checkpoint named by the counters."""
        tag = f"{state.update:07d}_{state.env_step:07d}"
        folder = self.run_dir / "checkpoints" / tag
        # Nothing trained since this checkpoint was written or loaded: it already is the state (a save now
        # would only add the RNG draws of setting up envs, which a resume from it makes again).
        if self.current == tag and folder.is_dir():
            return folder
        path = ckpt.save_checkpoint(
            self.run_dir, tag, policy, preprocessor, postprocessor, optimizer, state.state_dict(),
            buffer_arrays(online), keep=self.keep,
        )  # fmt: skip
        self.current = tag
        return path

    def newest_usable(self) -> tuple[Path | None, list[tuple[str, str]]]:
        """The newest checkpoint whose manifest verifies (None: none does), and the newer ones skipped as
        (name, reason); a checkpoint of the pickle era is refused in one line."""
        chosen, skipped = ckpt.newest_usable(self.run_dir)
        if chosen is not None and ckpt.is_legacy(chosen):
            raise UserError(ckpt.legacy_refusal(chosen))
        return chosen, skipped

    def load(self, checkpoint: Path, policy, optimizer) -> tuple[dict, dict]:
        """The checkpoint's weights into `policy`, its optimizer state into `optimizer`, its RNG states into
        the process's; returns (the run state, for RunState.load_state_dict; the online replay's arrays)."""
        weights = load_file(checkpoint / ckpt.PRETRAINED_DIR / "model.safetensors")
        missing, unexpected = policy.load_state_dict(weights, strict=False)
        missing = [k for k in missing if k != "update_count"]  # checkpoints from before it was saved
        if missing or unexpected:
            raise UserError(
                f"checkpoint {checkpoint} does not fit this policy (missing {missing[:4]}, unexpected "
                f"{unexpected[:4]}): resume with the policy settings of {self.run_dir}/train_config.json"
            )
        run_state, arrays = ckpt.load_training_state(checkpoint, optimizer)
        self.current = checkpoint.name
        return run_state, arrays

    def set_aside(self, chosen: Path | None, skipped: list[tuple[str, str]]) -> str:
        """Main process, after the restore, before anything is written: the checkpoints that did not load
        go to damaged_checkpoints/; on a fresh start (`chosen` None), the earlier run's files to
        before_fresh_start_<time>/ (deleted: never). Returns what was moved, for the resume's log line."""
        if chosen is not None:
            aside = resuming.move_damaged_aside(self.run_dir, skipped, chosen)
            return f"skipped {resuming.skipped_text(skipped)}; moved to {aside}" if skipped else ""
        if moved := resuming.move_earlier_run_aside(self.run_dir):
            aside, names = moved
            return f"the earlier run's {', '.join(names)} moved to {aside}"
        return ""
