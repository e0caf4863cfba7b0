"""A frozen LeRobot BC policy (ACT, Diffusion, ...) that proposes action sequences to the CQN-AS critic.

IBRL (Hu et al. 2023): the BC policy proposes, the critic chooses between that proposal and its own greedy
sequence by Q, when acting and in the TD target. `BCPrior` is the proposing half: it loads any LeRobot policy
folder or hub id with LeRobot's own factory and processors, keeps it in eval mode without gradients, and
maps raw observations (the dataset's keys and units) to its action chunk in raw action units.

The critic's preprocessor normalises observations, so the hybrid's preprocessor first keeps a raw copy of
what the BC policy reads under `observation.bc_raw.<name>` (`KeepRawObservationStep`); the policy hands
those to `propose`. Inside an exported CQN-AS folder the BC policy lives in `bc_policy/` (config, weights,
processors), so `lerobot-eval --policy.path=<export>` and hub push / pull carry both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from lerobot.configs.types import PipelineFeatureType, PolicyFeature
from lerobot.processor import ObservationProcessorStep, ProcessorStepRegistry
from torch import Tensor

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.policy.bc_path_check import check_bc_policy_path

BC_FOLDER = "bc_policy"  # the BC policy's folder inside an exported CQN-AS policy
RAW_PREFIX = "observation.bc_raw."
# Policies whose model reads observations as [B, n_obs_steps, ...] (ACT reads [B, ...]); n_obs_steps is 1 here
WITH_OBS_STEPS_AXIS = {"diffusion"}
SHARE_KEYS = {"greedy": "bc_share", "explore": "bc_share_acting"}  # decisions -> their logged share


def raw_key(key: str) -> str:
    """observation.state -> observation.bc_raw.state (kept by LeRobot's converters: an observation key)."""
    return RAW_PREFIX + key.removeprefix("observation.")


def parse_aliases(aliases: list[str]) -> dict[str, str]:
    """["observation.environment_state=observation.state"] -> {BC input key: dataset key}."""
    out = {}
    for item in aliases:
        bc_key, sep, data_key = item.partition("=")
        if not sep or not bc_key.strip() or not data_key.strip():
            raise ValueError(
                f"`--policy.bc_input_aliases` entry {item!r}: write <BC input key>=<dataset key>, e.g. "
                "observation.environment_state=observation.state"
            )
        out[bc_key.strip()] = data_key.strip()
    return out


@ProcessorStepRegistry.register("cqnas_keep_raw_observation")
@dataclass
class KeepRawObservationStep(ObservationProcessorStep):
    """Copies `keys` to `observation.bc_raw.*` before normalisation (what the BC policy reads, as the env or
    dataset gives it). The copy is the same tensor: no memory is copied."""

    keys: list[str] = field(default_factory=list)

    def observation(self, observation: dict) -> dict:
        out = dict(observation)
        for key in self.keys:
            if key in observation:
                out[raw_key(key)] = observation[key]
        return out

    def get_config(self) -> dict[str, Any]:
        return {"keys": list(self.keys)}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def resolve_path(path: str, parent: str | Path | None) -> str:
    """A relative bc_policy_path inside a policy folder (an export's `bc_policy`) -> that folder's path."""
    if parent is not None and not Path(path).is_absolute() and (Path(parent) / path).is_dir():
        return str(Path(parent) / path)
    return path


class BCPrior:
    """The frozen BC policy with its pre / post processors: raw observations -> raw action chunk [B, C, D].

    input_map: {BC input key: dataset key} for every BC input (identity unless aliased).
    """

    def __init__(self, policy, preprocessor, postprocessor, input_map: dict[str, str], path: str):
        self.policy, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.input_map, self.path = input_map, path

    @classmethod
    def load(cls, path: str, device: str, dataset_features: dict, action_dim: int, steps: int,
             aliases: list[str]) -> BCPrior:  # fmt: skip
        """Load with LeRobot's factory; refuse in one line a policy whose inputs or actions do not fit."""
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        check_bc_policy_path(path)  # each wrong value its own line, before LeRobot opens it
        where = f"`--policy.bc_policy_path={path}`"
        try:
            cfg = PreTrainedConfig.from_pretrained(path)
        except (OSError, ValueError) as err:
            raise ValueError(
                f"{where}: not a LeRobot policy folder or hub id ({type(err).__name__})"
            ) from err
        cfg.device = device
        input_map = {k: k for k in cfg.input_features} | {
            k: v for k, v in parse_aliases(aliases).items() if k in cfg.input_features
        }
        for bc_key, data_key in input_map.items():
            want = tuple(cfg.input_features[bc_key].shape)
            have = dataset_features.get(data_key)
            if have is None:
                hint = next((k for k, s in dataset_features.items() if tuple(s) == want), None)
                fix = (f"map it: --policy.bc_input_aliases='[{bc_key}={hint}]'" if hint
                       else "train the BC policy on this dataset's features")  # fmt: skip
                raise ValueError(
                    f"{where}: the BC policy reads `{bc_key}` {want}, which the dataset lacks; {fix}"
                )
            if tuple(have) != want:
                raise ValueError(
                    f"{where}: the BC policy reads `{bc_key}` of shape {want}, the dataset's `{data_key}` is "
                    f"{tuple(have)}: use a BC policy trained on this dataset"
                )
        action = cfg.output_features.get(bl.ACTION)
        if action is None or tuple(action.shape) != (action_dim,):
            shape = None if action is None else tuple(action.shape)
            raise ValueError(
                f"{where}: the BC policy's action is {shape}, the dataset's is ({action_dim},): use a BC policy "
                "trained on this dataset"
            )
        if getattr(cfg, "n_obs_steps", 1) != 1:
            raise ValueError(
                f"{where}: the BC policy stacks n_obs_steps={cfg.n_obs_steps} observations; proposals are "
                "made from one frame: train it with --policy.n_obs_steps=1"
            )
        policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
        policy.eval().requires_grad_(False)
        pre, post = make_pre_post_processors(
            cfg, pretrained_path=path,
            preprocessor_overrides={"device_processor": {"device": device}},
            postprocessor_overrides={"device_processor": {"device": device}},
        )  # fmt: skip
        prior = cls(policy, pre, post, input_map, path)
        if prior.chunk_size < steps:
            raise ValueError(
                f"{where}: its action chunk has {prior.chunk_size} steps, fewer than the critic's sequence "
                f"(--policy.action_sequence={steps}): train the BC policy with a chunk of at least {steps}"
            )
        return prior

    @property
    def chunk_size(self) -> int:
        cfg = self.policy.config
        return int(getattr(cfg, "n_action_steps", None) if cfg.type == "diffusion" else cfg.chunk_size)

    @property
    def dataset_keys(self) -> list[str]:
        """The dataset keys the BC policy reads (each once)."""
        return list(dict.fromkeys(self.input_map.values()))

    @torch.no_grad()
    def propose(self, raw: dict[str, Tensor]) -> Tensor:
        """raw {dataset key: [B, ...]} (states as stored, images float in [0, 1]) -> actions [B, C, D]."""
        batch = {bc_key: raw[data_key] for bc_key, data_key in self.input_map.items()}
        n = len(next(iter(batch.values())))
        batch["task"] = [""] * n  # language-conditioned policies read it; ACT / Diffusion ignore it
        batch = self.preprocessor(batch)
        if self.policy.config.type in WITH_OBS_STEPS_AXIS:
            batch = {k: v[:, None] if k.startswith("observation.") else v for k, v in batch.items()}
        chunk = self.policy.predict_action_chunk(batch)  # [B, C, D] normalised
        return self.postprocessor(chunk).to(next(iter(raw.values())).device).float()

    def save(self, folder: Path) -> None:
        """The BC policy as a LeRobot policy folder (config, weights, processors)."""
        self.policy.save_pretrained(folder)
        self.preprocessor.save_pretrained(folder)
        self.postprocessor.save_pretrained(folder)


class BCProposer(torch.nn.Module):
    """The BC prior as the critic sees it: the candidate sequences it offers in the critic's action space
    [-1, 1] (`bc_samples` chunks of the BC policy, `bc_perturbations` perturbed copies of the first one, and
    the box around it that the critic searches when `bc_box_radius` > 0), the proposals it caches per stored
    frame for the TD target, and how often the critic took a candidate. Its buffers (the preprocessor's action
    range) are saved with the critic's weights; the BC policy itself is a plain attribute, frozen, saved beside
    them (bc_policy/)."""

    def __init__(self, prior: BCPrior, config, action_dim: int, low: Tensor | None, high: Tensor | None):
        super().__init__()
        self.prior, self.steps = prior, config.action_sequence
        self.samples, self.perturbations = config.bc_samples, config.bc_perturbations
        self.perturbation_std, self.box_radius = config.bc_perturbation_std, config.bc_box_radius
        self.register_buffer("action_low", torch.full((action_dim,), -1.0) if low is None else low)
        self.register_buffer("action_high", torch.ones(action_dim) if high is None else high)
        self.choices = {"explore": [0, 0], "greedy": [0, 0]}  # [BC sequence taken, decisions]
        self.critic_may_override = True  # False: every decision takes the first proposal (BC-only warm-up)

    def to_critic(self, raw: Tensor) -> Tensor:
        """BC chunks in raw action units [..., C, D] -> their first K steps in [-1, 1] (LeRobot's MIN_MAX:
        2 (x - min) / (max - min) - 1, a zero range counted as 1e-8; outside the range clipped)."""
        low, high = self.action_low, self.action_high
        span = torch.where(high > low, high - low, torch.full_like(high, 1e-8))
        return (2 * (raw[..., : self.steps, :] - low) / span - 1).clamp(-1.0, 1.0)

    def sample(self, raw: dict[str, Tensor]) -> Tensor:
        """`samples` chunks of the BC policy per state [B, M, C, D] (raw units) at raw observations [B, ...]."""
        if self.samples == 1:
            return self.prior.propose(raw)[:, None]
        n = len(next(iter(raw.values())))
        tiled = {k: v.repeat(self.samples, *[1] * (v.dim() - 1)) for k, v in raw.items()}  # sample-major
        chunks = self.prior.propose(tiled)  # [M * B, C, D]
        return chunks.view(self.samples, n, *chunks.shape[1:]).transpose(0, 1)

    @torch.no_grad()
    def raw_proposals(self, frames: dict, batch_size: int = 512) -> Tensor:
        """Proposals (first K steps, raw action units) [N, M, K, D] of stored frames {key: [N, ...]}: demos
        when loaded, online episodes when stored (once per frame; the TD target looks them up)."""
        keys, n = self.prior.dataset_keys, len(next(iter(frames.values())))
        device = self.action_low.device
        parts = [
            self.sample(frames_as_raw({k: frames[k][i : i + batch_size] for k in keys}, keys, device))
            for i in range(0, n, batch_size)
        ]
        return torch.cat(parts)[:, :, : self.steps].cpu()

    def side_columns(self, frames: dict) -> dict[str, np.ndarray]:
        """The replay's side columns for stored rows {key: [N, ...]}: the cached proposals under bc_proposal."""
        return {bl.BC_PROPOSAL: self.raw_proposals(frames).numpy()}

    def proposal(self, batch: dict[str, Tensor], slot: int = -1) -> Tensor:
        """The proposals [N, M, K, D] in the critic's space at the raw observation copies of a preprocessed
        batch (KeepRawObservationStep); a frame window [N, T, ...] is read at `slot`."""
        raw = {}
        for key in self.prior.dataset_keys:
            x = batch[raw_key(key)]
            frame_dims = 3 if bl.is_image_key(key) else 1
            raw[key] = x[:, slot] if x.dim() > frame_dims + 1 else x
        return self.to_critic(self.sample(raw))

    def with_bootstrap_proposal(self, batch: dict[str, Tensor], next_slot: int) -> dict[str, Tensor]:
        """batch[bc_proposal] [N, M, K, D] in the critic's space: cqnas-train's replay carries it in raw units
        (cached per frame); lerobot-train's batches do not, so it is proposed here from the observation o_{t+H}."""
        if bl.BC_PROPOSAL in batch:
            return {**batch, bl.BC_PROPOSAL: self.to_critic(batch[bl.BC_PROPOSAL].float())}
        return {**batch, bl.BC_PROPOSAL: self.proposal(batch, next_slot)}

    def candidates(self, proposals: Tensor) -> Tensor:
        """The sampled proposals [N, M, K, D] and `perturbations` noisy copies of the first: [N, M + P, K, D]."""
        if not self.perturbations:
            return proposals
        base = proposals[:, :1]
        noise = torch.randn(len(base), self.perturbations, *base.shape[2:], device=base.device)
        return torch.cat([proposals, (base + self.perturbation_std * noise).clamp(-1.0, 1.0)], dim=1)

    def box(self, proposals: Tensor) -> tuple[Tensor, Tensor] | None:
        """The box [p - r, p + r] around the first proposal p [N, K, D] that the critic searches (None: no box)."""
        if self.box_radius <= 0:
            return None
        centre = proposals[:, 0]
        return centre - self.box_radius, centre + self.box_radius

    def count(self, kind: str, taken: Tensor) -> None:
        chosen, total = self.choices[kind]
        self.choices[kind] = [chosen + int(taken.sum()), total + len(taken)]

    def pop_share(self, kind: str) -> float | None:
        """Share of decisions (acting: "explore", evaluation: "greedy") that took a BC candidate since the
        last call; None if there were none."""
        chosen, total = self.choices[kind]
        self.choices[kind] = [0, 0]
        return chosen / total if total else None

    def choice_metrics(self, kind: str) -> dict[str, float | None]:
        """The logged share of `kind`'s decisions that took a BC candidate since the last call: an
        evaluation row's bc_share ("greedy"), a metrics row's bc_share_acting ("explore")."""
        return {SHARE_KEYS[kind]: self.pop_share(kind)}


class NullProposer:
    """The proposer of plain CQN-AS (no BC prior): no side columns for the replay, no choices to report, so
    the trainer treats a run with a prior and one without the same way."""

    critic_may_override = True  # nothing to warm up with

    def side_columns(self, frames: dict) -> dict[str, np.ndarray]:
        return {}

    def choice_metrics(self, kind: str) -> dict[str, float | None]:
        return {}


def frames_as_raw(frames: dict, keys: list[str], device) -> dict[str, Tensor]:
    """Replay / dataset frames (states float, cameras uint8 [N, 3, h, w]) -> what `propose` reads."""
    out = {}
    for key in keys:
        x = torch.tensor(np.asarray(frames[key]), device=device)  # a copy: stored arrays may be read-only
        out[key] = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
    return out
