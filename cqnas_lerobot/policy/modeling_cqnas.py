"""CQN-AS as a LeRobot policy: coarse-to-fine critic over action sequences, trained with TD + demo losses.

forward() consumes the batch of `cqnas_lerobot.batch_layout` after the preprocessor (state z-normalised,
action scaled to [-1, 1]); acting keeps its own frame-stack history, since environments give single frames. With a BC prior
(`bc_policy_path`, bc_prior.py) the critic chooses among its own greedy sequence and the BC prior's candidates
(its chunks, perturbed copies, the critic's search in a box around the chunk), by the value the TD loss gives
a taken sequence (sequence_value.py), in one batched critic call, when acting and in the TD target; with
`choice_critics` > 1 by the lowest of that many critics' values (IBRL's ensemble minimum).
"""

import copy
import os
from collections import deque
from pathlib import Path

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.policy import c51, codec, losses
from cqnas_lerobot.policy.bc_prior import BC_FOLDER, BCPrior, BCProposer, resolve_path
from cqnas_lerobot.policy.configuration_cqnas import CQNASConfig
from cqnas_lerobot.policy.dataset_labels import DatasetLabeller
from cqnas_lerobot.policy.folder_files import check_policy_folder
from cqnas_lerobot.policy.networks import ConvEncoder, Critic, random_shift
from cqnas_lerobot.policy.open_loop import OpenLoopExecutor
from cqnas_lerobot.policy.processor_cqnas import widen_action_stats
from cqnas_lerobot.policy.sequence_value import (
    choose,
    gather_bins,
    lowest_scores,
    score_candidates,
    sequence_score,
)
from cqnas_lerobot.policy.temporal_ensemble import TemporalEnsembler

ACTING_STATE = ("_history", "_new_episode", "_open_loop", "_ensembler")


class CQNASPolicy(PreTrainedPolicy):
    config_class = CQNASConfig
    name = "cqnas"

    def __init__(self, config: CQNASConfig, dataset_stats=None, dataset_meta=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.image_keys = sorted(config.image_features)
        self.state_keys = [k for k, ft in config.input_features.items() if ft.type.name in ("STATE", "ENV")]
        s, c = config.frame_stack, config
        self.action_dim = config.action_feature.shape[0]
        self.encoders = torch.nn.ModuleDict(
            {k.replace(".", "_"): ConvEncoder(3 * s, c.image_size) for k in self.image_keys}
        )
        img_dim = sum(e.out_dim for e in self.encoders.values())
        state_dim = s * sum(config.input_features[k].shape[0] for k in self.state_keys)
        self.atoms = c.atoms if c.use_distributional else 1
        make_critic = lambda: Critic(img_dim, state_dim, self.action_dim, c.action_sequence, c.levels,  # noqa: E731
                                     c.bins, self.atoms, c.feature_dim, c.hidden_dim, c.use_dueling,
                                     c.image_mlp_layers, gru=c.critic == "action_sequence")  # fmt: skip
        self.critic = make_critic()
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        # IBRL's ensemble minimum: further critics that only lower the scores of the choice among candidates
        self.choice_critics = torch.nn.ModuleList([make_critic() for _ in range(c.choice_critics - 1)])
        self.choice_critics_target = copy.deepcopy(self.choice_critics).requires_grad_(False)
        # Optimizer steps seen by update(): saved with the weights, so lerobot-train --resume goes on with
        # the target-update schedule (hard copies every N updates) where the checkpoint left it.
        self.register_buffer("update_count", torch.zeros((), dtype=torch.long))
        self._host_update_count: int | None = None  # update_count on the host, read once (update())
        # torch.compile of the update's loss graph and of the greedy chunk (acting); eager by default.
        self._compute_losses = (
            torch.compile(self.compute_losses) if c.use_torch_compile else self.compute_losses
        )
        self._greedy_bins = torch.compile(self.greedy_bins) if c.use_torch_compile else self.greedy_bins
        self.register_buffer("support", c51.make_support(c.v_min, c.v_max, c.atoms), persistent=False)
        self.register_buffer("level_ids", torch.arange(c.levels), persistent=False)
        # Reward / terminal / demo labels of lerobot-train batches from the dataset metadata (labels.py's rule).
        self.labeller = DatasetLabeller(
            config.label_rule, config.horizon, dataset_meta, [bl.ACTION, *self.state_keys],
            return_gamma=c.gamma if c.calql_weight > 0 else None,
        )  # fmt: skip
        self.bc: BCProposer | None = None
        if c.bc_policy_path:
            self._attach_bc_prior(
                getattr(dataset_meta, "stats", None) if dataset_stats is None else dataset_stats
            )
        self._explore = False
        self.reset()

    # -------------------------------------------------------------------------------------------- BC prior
    def _attach_bc_prior(self, stats: dict | None) -> None:
        """The frozen BC policy, and the critic's action space it maps into: the preprocessor's MIN_MAX range
        (the dataset's action stats widened by action_margin; from_pretrained loads it with the weights)."""
        c = self.config
        features = {k: tuple(ft.shape) for k, ft in c.input_features.items()}
        prior = BCPrior.load(c.bc_policy_path, c.device or "cpu", features, self.action_dim,
                             c.action_sequence, c.bc_input_aliases)  # fmt: skip
        low = high = None
        if stats and bl.ACTION in stats:
            action = widen_action_stats(stats, c.action_margin)[bl.ACTION]
            low, high = (torch.as_tensor(action[k], dtype=torch.float32).reshape(-1) for k in ("min", "max"))
        self.bc = BCProposer(prior, c, self.action_dim, low, high)

    def _save_pretrained(self, save_directory: Path, state_dict=None) -> None:
        """LeRobot's policy folder; with a BC prior also the BC policy in bc_policy/ (the config points there)."""
        if self.bc is None:
            return super()._save_pretrained(save_directory, state_dict)
        self.bc.prior.save(Path(save_directory) / BC_FOLDER)
        path, self.config.bc_policy_path = self.config.bc_policy_path, BC_FOLDER
        try:
            super()._save_pretrained(save_directory, state_dict)
        finally:
            self.config.bc_policy_path = path

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: CQNASConfig | None = None, **kwargs):
        """As LeRobot's; a BC prior saved inside the folder (bc_policy/) is found there or on the hub."""
        check_policy_folder(pretrained_name_or_path)  # a missing weights file named in one line
        hub = {k: kwargs[k] for k in ("revision", "token", "cache_dir", "force_download") if k in kwargs}
        if config is None:
            config = CQNASConfig.from_pretrained(pretrained_name_or_path, **hub)
        if config.bc_policy_path:
            config.bc_policy_path = _locate_bc_policy(
                config.bc_policy_path, str(pretrained_name_or_path), hub
            )
        return super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)

    # ----------------------------------------------------------------------------------------------- API
    def get_optim_params(self) -> list:
        targets = ("critic_target.", "choice_critics_target.")
        return [p for n, p in self.named_parameters() if not n.startswith(targets)]

    def exploration(self, enabled: bool = True) -> "CQNASPolicy":
        """Switch Gaussian exploration noise (std `exploration_std`, placed by `exploration_noise`). Off by default."""
        self._explore = enabled
        return self

    def reset(self) -> None:
        self._history: dict[str, deque] = {}
        self._new_episode: Tensor | None = None  # [B] envs whose next frame starts an episode
        self._open_loop = OpenLoopExecutor(self.config.action_sequence)
        self._ensembler = TemporalEnsembler(self.config.temporal_ensemble_m, self.config.action_sequence)

    def acting_state(self) -> dict:
        """The running episodes' acting state (frame history, ensemble, open-loop plan), to put back with
        `restore_acting_state` after an evaluation interrupts them."""
        return copy.deepcopy({k: v for k, v in vars(self).items() if k in ACTING_STATE})

    def restore_acting_state(self, state: dict) -> None:
        vars(self).update(state)

    def reset_envs(self, mask: Tensor) -> None:
        """reset() for the envs where `mask` [B] is True only (vector envs that autoreset one env)."""
        mask = mask.bool().view(-1)
        self._new_episode = mask if self._new_episode is None else self._new_episode | mask
        self._ensembler.reset_envs(mask)

    def _load_from_state_dict(self, *args, **kwargs) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        self._host_update_count = None  # a loaded update_count is read again

    @torch.no_grad()
    def update(self) -> None:
        """Polyak update of the target critics every `critic_target_update_freq` optimizer steps;
        lerobot-train calls it after every optimizer step."""
        self.update_count += 1
        # its host copy: reading the buffer (on the device) every update would sync with it
        self._host_update_count = (
            int(self.update_count) if self._host_update_count is None else self._host_update_count + 1
        )
        if self._host_update_count % self.config.critic_target_update_freq:
            return
        online = [p.data for m in (self.critic, self.choice_critics) for p in m.parameters()]
        target = [p.data for m in (self.critic_target, self.choice_critics_target) for p in m.parameters()]
        torch._foreach_lerp_(target, online, self.config.critic_target_tau)

    # ------------------------------------------------------------------------------------------- training
    def forward(self, batch: dict[str, Tensor], host_metrics: bool = True) -> tuple[Tensor, dict]:
        """(loss, metrics as Python floats, as lerobot-train logs them: one host sync per metric).
        host_metrics=False: the metrics as detached tensors, synced only when logged (cqnas-train)."""
        batch = self.label_rewards(batch)
        if self.bc is not None and self.config.bc_in_target:
            batch = self.bc.with_bootstrap_proposal(batch, self.config.frame_stack - 1 + self.config.horizon)
        loss, metrics = self._compute_losses(batch)
        if not host_metrics:
            return loss, {k: v.detach() for k, v in metrics.items()}
        return loss, {k: v.item() for k, v in metrics.items()}

    def compute_losses(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
        """The update's loss and its metrics as 0-d tensors (no host sync inside: torch.compile-able)."""
        cfg, s, h = self.config, self.config.frame_stack, self.config.horizon
        action = batch[bl.ACTION].clamp(-1.0, 1.0)  # [N, K, D]
        idx = codec.encode(action, cfg.levels, cfg.bins).movedim(0, 1)  # [N, L, K, D]
        prev = codec.previous_level_actions(idx.movedim(1, 0), cfg.bins).movedim(0, 1)
        pad = batch.get(bl.ACTION + bl.PAD_SUFFIX)  # steps past the episode end (last action repeated)
        masked = pad is not None and cfg.padded_steps == "mask"
        valid = (~pad.bool()).float() if masked else torch.ones_like(action[..., 0])
        weight = valid[:, None, :, None].expand_as(idx).float()  # over [N, L, K, D]
        demo = self.demo_flags(batch).float()

        with self._autocast():
            img, state = self.observation_features(batch, slice(0, s), augment=self.training)
            with torch.no_grad():
                next_img, next_state = self.observation_features(
                    batch, slice(h, h + s), augment=self.training
                )
                t_logits, bc_taken = self.bootstrap_logits(next_img, next_state, batch.get(bl.BC_PROPOSAL))
            logits = self.critic(self.critic.embed(img, state), prev, self.level_ids).float()
            member_logits = [
                m(m.embed(img, state), prev, self.level_ids).float() for m in self.choice_critics
            ]

        # Episode ends: terminal -> no bootstrap; time limit -> bootstrap from o_{t+m} (batch_layout).
        with torch.no_grad():
            terminal = batch[bl.TERMINAL].bool().view(-1) if bl.TERMINAL in batch else demo.bool()
            returns, discount, has_target = losses.bootstrap_targets(
                batch[bl.REWARD].float().view(len(action), -1)[:, :h],
                batch.get(bl.REWARD + bl.PAD_SUFFIX),
                self.next_obs_is_pad(batch, slice(s, s + h)),
                terminal,
                cfg.gamma,
            )
            r, g = returns.view(-1, 1, 1, 1), discount.view(-1, 1, 1, 1)
            if cfg.use_distributional:
                target = c51.project(torch.softmax(t_logits, -1), r, g, self.support, cfg.v_min, cfg.v_max)
            else:
                target = r + g * t_logits[..., 0]

        td_weight = weight * has_target.view(-1, 1, 1, 1)
        loss, terms, chosen = self.critic_objective(logits, idx, target, td_weight, weight, demo, batch)
        for member in member_logits:  # the choice critics learn from the same target and demo losses
            loss = loss + self.critic_objective(member, idx, target, td_weight, weight, demo, batch)[0]
        info = {"td_loss": terms.pop("td_loss"), "demo_fraction": demo.mean()}
        if bc_taken is not None:
            info["bc_share_target"] = bc_taken.float().mean()
        info.update(terms)
        with torch.no_grad():
            q_chosen = c51.expected_q(chosen, self.support) if cfg.use_distributional else chosen[..., 0]
        info.update(q_mean=q_chosen.mean(), return_mean=returns.mean())
        return loss, info

    def critic_objective(self, logits: Tensor, idx: Tensor, target: Tensor, td_weight: Tensor, weight: Tensor,
                         demo: Tensor, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, Tensor], Tensor]:  # fmt: skip
        """One critic's loss from its outputs `logits` [N, L, K, D, B, A] at the taken bins `idx` [N, L, K, D]:
        TD towards `target` (weighted by `td_weight`), and on demo samples the margin, dominance and Cal-QL
        terms (weighted by `weight`, the valid entries). (loss, its terms detached, the taken bins' outputs)."""
        cfg = self.config
        chosen = gather_bins(logits, idx)  # [N, L, K, D, A]
        if cfg.use_distributional:
            td = losses.td_cross_entropy(chosen, target)
            q = c51.expected_q(logits, self.support)  # [N, L, K, D, B]
        else:
            td = 0.5 * (chosen[..., 0] - target) ** 2
            q = logits[..., 0]
        critic_loss = losses.masked_mean(td, td_weight)
        terms = {"td_loss": critic_loss.detach()}
        loss = cfg.critic_lambda * critic_loss
        per_sample = weight.sum((1, 2, 3)).clamp(min=1.0)  # valid (level, step, dim) entries per sample
        if cfg.use_margin_loss:
            margin = (losses.margin_loss(q, idx, cfg.bc_margin) * weight).sum((1, 2, 3)) / per_sample
            margin = losses.masked_mean(margin, demo)
            loss = loss + cfg.bc_lambda * margin
            terms["margin_loss"] = margin.detach()
        if cfg.use_dominance_loss:
            dominance = (losses.dominance_loss(logits, idx) * weight).sum((1, 2, 3)) / per_sample
            dominance = losses.masked_mean(dominance, demo)
            loss = loss + cfg.bc_lambda * dominance
            terms["dominance_loss"] = dominance.detach()
        if cfg.calql_weight > 0:  # Cal-QL: the best bin's value not above the demo's Monte-Carlo return
            over = losses.calibration_excess(q, batch[bl.MC_RETURN].float())
            calibration = losses.masked_mean((over * weight).sum((1, 2, 3)) / per_sample, demo)
            loss = loss + cfg.calql_weight * calibration
            terms["calibration_loss"] = calibration.detach()
        return loss, terms, chosen

    def bootstrap_logits(self, next_img, next_state, proposal: Tensor | None) -> tuple[Tensor, Tensor | None]:
        """The target critic's outputs [N, L, K, D, A] at the sequence bootstrapped from s': the online
        critic's greedy one (double-Q, as the authors), or the best of it and the BC prior's candidates built
        from the proposals [N, M, K, D] by the target critic's score (IBRL's bootstrap; Q-chunking's best-of-N).
        Also which samples took a BC candidate (None: no prior)."""
        cfg = self.config
        online_hws = self.critic.embed(next_img, next_state)
        next_idx = self.greedy_bins(self.critic, online_hws)
        next_prev = codec.previous_level_actions(next_idx.movedim(1, 0), cfg.bins).movedim(0, 1)
        hws = self.critic_target.embed(next_img, next_state)
        greedy = gather_bins(self.critic_target(hws, next_prev, self.level_ids), next_idx).float()
        if proposal is None:
            return greedy, None
        offered = self.bc_candidates(self.critic, online_hws, proposal)
        logits, scores = score_candidates(self.critic_target, hws, offered, self.level_ids, cfg.bins, self.support,
                                          cfg.use_distributional)  # fmt: skip
        scores = torch.cat([sequence_score(greedy, self.support, cfg.use_distributional)[:, None], scores], 1)
        if len(self.choice_critics_target):
            every_sequence = torch.cat([codec.decode(next_idx.movedim(1, 0), cfg.bins)[:, None], offered], 1)
            scores = lowest_scores(self.choice_critics_target, next_img, next_state, every_sequence, scores,
                                   self.level_ids, cfg.bins, self.support, cfg.use_distributional)  # fmt: skip
        pick = choose(scores, cfg.bc_selection, cfg.bc_softmax_beta, cfg.bc_preference)
        every = torch.cat([greedy[None], logits])  # [1 + C, N, L, K, D, A]
        return every[pick, torch.arange(len(pick), device=pick.device)], pick > 0

    def bc_candidates(self, search_critic: Critic, search_hws: list[Tensor], proposal: Tensor) -> Tensor:
        """The BC prior's candidates [N, C, K, D]: its proposals [N, M, K, D] (with their perturbed copies), and
        with a box the greedy sequence of `search_critic` restricted to it."""
        offered = self.bc.candidates(proposal)
        box = self.bc.box(proposal)
        if box is None:
            return offered
        boxed = codec.decode(self.greedy_bins(search_critic, search_hws, box).movedim(1, 0), self.config.bins)
        return torch.cat([offered, boxed[:, None]], dim=1)

    # --------------------------------------------------------------------------------------------- acting
    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Greedy action sequence [B, K, D] (normalised) for stacked, or single-frame, observations."""
        stacked = self._stack_observation(batch, push=False)
        return self._plan(stacked, batch, explore=False)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], explore: bool | None = None, **kwargs) -> Tensor:
        """One action [B, D] per environment. `explore` overrides the `exploration()` switch for this call."""
        cfg = self.config
        stacked = self._stack_observation(batch, push=True)
        new_episode, self._new_episode = self._new_episode, None
        explore = self._explore if explore is None else explore
        plan = lambda: self._plan(stacked, batch, explore)  # noqa: E731
        if cfg.execution == "open_loop":
            action = self._open_loop.action(plan, len(next(iter(stacked.values()))), new_episode)
        elif cfg.execution == "first_action":
            action = plan()[:, 0]
        else:
            action = self._ensembler.update(plan())
        if explore and cfg.exploration_noise == "executed":
            action = (action + cfg.exploration_std * torch.randn_like(action)).clamp(-1.0, 1.0)
        return action

    def _plan(self, stacked: dict[str, Tensor], batch: dict[str, Tensor], explore: bool) -> Tensor:
        """The sequence [B, K, D] to execute: the acting critic's greedy one (plus exploration noise when exploring
        with exploration_noise="critic_sequence"); with a BC prior, the best of it and the BC prior's candidates,
        by the acting critic's score; the first BC proposal while the critic may not override it yet (a BC-only
        warm-up)."""
        cfg = self.config
        target = cfg.acting_critic == "target"
        critic = self.critic_target if target else self.critic
        choice_critics = self.choice_critics_target if target else self.choice_critics
        with self._autocast():
            img, state = self.observation_features(stacked, slice(0, cfg.frame_stack), augment=False)
            hws = critic.embed(img, state)
            own = codec.decode(self._greedy_bins(critic, hws).movedim(1, 0), cfg.bins)
            if explore and cfg.exploration_noise == "critic_sequence":
                own = (own + cfg.exploration_std * torch.randn_like(own)).clamp(-1.0, 1.0)
            if self.bc is None:
                return own
            proposal = self.bc.proposal(batch)
            if not self.bc.critic_may_override:
                self.bc.count("explore" if explore else "greedy", torch.ones(len(own), dtype=torch.bool))
                return proposal[:, 0]
            every = torch.cat(
                [own[:, None], self.bc_candidates(critic, hws, proposal)], dim=1
            )  # [B, 1 + C, K, D]
            _, scores = score_candidates(critic, hws, every, self.level_ids, cfg.bins, self.support,
                                         cfg.use_distributional)  # fmt: skip
            scores = lowest_scores(choice_critics, img, state, every, scores, self.level_ids, cfg.bins,
                                   self.support, cfg.use_distributional)  # fmt: skip
        pick = choose(scores, cfg.bc_selection, cfg.bc_softmax_beta, cfg.bc_preference)
        self.bc.count("explore" if explore else "greedy", pick > 0)
        return every[torch.arange(len(pick), device=pick.device), pick]

    def _stack_observation(self, batch: dict[str, Tensor], push: bool) -> dict[str, Tensor]:
        """Stacks the last S frames per key into [B, S, ...]; inputs that already have S frames pass through."""
        s, out = self.config.frame_stack, {}
        for key in self.image_keys + self.state_keys:
            x = batch[key]
            if x.dim() == (5 if key in self.image_keys else 3):
                out[key] = x
                continue
            hist = self._history.get(key)
            if hist is None or hist[-1].shape != x.shape:
                hist = deque([x] * s, maxlen=s)  # episode start: repeat the first frame (LeRobot's padding)
            else:
                if self._new_episode is not None:  # envs that just reset: their history is the new frame
                    m = self._new_episode.to(x.device).view(-1, *[1] * (x.dim() - 1))
                    hist = [torch.where(m, x, old) for old in hist]
                hist = deque(hist, maxlen=s)
                hist.append(x)
            if push:
                self._history[key] = hist
            out[key] = torch.stack(list(hist), dim=1)
        return out

    # ----------------------------------------------------------------------------------------- components
    def observation_features(
        self, batch, frames: slice, augment: bool
    ) -> tuple[Tensor | None, Tensor | None]:
        """Encoded images [N, img_dim] and flattened state [N, S*D_s] of the frames `frames` of the window."""
        img = None
        if self.image_keys:
            feats = []
            for key in self.image_keys:
                x = batch[key][:, frames]  # [N, S, 3, h, w]
                x = x.reshape(x.shape[0], -1, *x.shape[-2:])
                if x.shape[-1] != self.config.image_size or x.shape[-2] != self.config.image_size:
                    x = torch.nn.functional.interpolate(
                        x.float(), size=self.config.image_size, mode="bilinear", antialias=True
                    )
                if augment and self.config.random_shift_pad > 0:
                    x = random_shift(x, self.config.random_shift_pad)
                feats.append(self.encoders[key.replace(".", "_")](x))
            img = torch.cat(feats, dim=-1)
        state = None
        if self.state_keys:
            state = torch.cat([batch[k][:, frames].flatten(1) for k in self.state_keys], dim=-1).float()
        return img, state

    @torch.no_grad()
    def greedy_bins(
        self, critic: Critic, hws: list[Tensor], box: tuple[Tensor, Tensor] | None = None
    ) -> Tensor:
        """Greedy coarse-to-fine bins [N, L, K, D]; a level whose bins are all within 1e-4 picks at random.
        box (low, high) [N, K, D]: every level chooses among the bins that meet the box only."""
        cfg = self.config
        n, k, d = hws[0].shape[0], cfg.action_sequence, self.action_dim
        prev = hws[0].new_zeros(n, 1, k, d, dtype=torch.float32)
        out = []
        for level in range(cfg.levels):
            logits = critic(hws, prev, self.level_ids[level : level + 1]).float()[:, 0]  # [N, K, D, B, A]
            q = c51.expected_q(logits, self.support) if cfg.use_distributional else logits[..., 0]
            if box is None:
                best = q.argmax(-1)
                flat = (q.amax(-1) - q.amin(-1)) < 1e-4
                best = torch.where(flat, torch.randint_like(best, cfg.bins), best)
            else:
                best = _best_in_box(q, prev[:, 0], box, level, cfg.bins)
            prev = codec.level_midpoint(prev, best[:, None], level, cfg.bins)
            out.append(best)
        return torch.stack(out, dim=1)

    def label_rewards(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """lerobot-train batches (they carry `index`) get next.reward / next.done / demo from the dataset
        metadata by the rule of cqnas_lerobot/data/labels.py; cqnas-train's batches come labelled."""
        return self.labeller(batch)

    def demo_flags(self, batch: dict[str, Tensor]) -> Tensor:
        """batch["demo"] (our samplers, or label_rewards under lerobot-train); without it every sample
        counts as a demo (offline data assumed successful)."""
        if bl.DEMO in batch:
            return batch[bl.DEMO].bool().view(-1)
        return torch.ones(batch[bl.ACTION].shape[0], dtype=torch.bool, device=batch[bl.ACTION].device)

    def next_obs_is_pad(self, batch: dict[str, Tensor], slots: slice) -> Tensor | None:
        """is_pad [N, H] of the observation slots t+1 .. t+H (None when the batch carries no masks)."""
        for key in self.state_keys + self.image_keys:
            pad = batch.get(key + bl.PAD_SUFFIX)
            if pad is not None:
                return pad[:, slots].bool()
        return None

    def _autocast(self):
        device = self.support.device.type
        return torch.autocast(device, dtype=torch.bfloat16, enabled=self.config.use_bf16_autocast)


def _best_in_box(q: Tensor, mid: Tensor, box: tuple[Tensor, Tensor], level: int, bins: int) -> Tensor:
    """The greedy bin [N, K, D] of q [N, K, D, B] among the bins of the interval centred at `mid` [N, K, D]
    (level `level`) that meet the box [low, high]; all within 1e-4: one of those at random."""
    width = 2.0 / bins**level
    edges = (mid - width / 2)[..., None] + torch.arange(bins + 1, device=q.device) * (width / bins)
    meets = (edges[..., 1:] > box[0][..., None]) & (edges[..., :-1] < box[1][..., None])
    masked = q.masked_fill(~meets, float("-inf"))
    best = masked.argmax(-1)
    spread = masked.amax(-1) - q.masked_fill(~meets, float("inf")).amin(-1)
    anywhere = torch.rand_like(q).masked_fill(~meets, -1.0).argmax(-1)
    return torch.where(spread < 1e-4, anywhere, best)


def _locate_bc_policy(path: str, pretrained: str, hub: dict) -> str:
    """The BC policy of a saved CQN-AS policy: bc_policy/ beside its config (a folder, or fetched from the
    hub repo the policy came from); any other path or hub id as given."""
    if os.path.isdir(pretrained) or Path(path).is_absolute() or path != BC_FOLDER:
        return resolve_path(path, pretrained if os.path.isdir(pretrained) else None)
    from huggingface_hub import snapshot_download

    local = snapshot_download(pretrained, allow_patterns=[f"{BC_FOLDER}/*"], **hub)
    return str(Path(local) / BC_FOLDER)
