"""CQN-AS as a LeRobot policy: coarse-to-fine critic over action sequences, trained with TD + demo losses.

forward() consumes the batch of `cqnas_lerobot.batch_layout` after the preprocessor (state z-normalised,
action scaled to [-1, 1]); acting keeps its own frame-stack history, since environments give single frames.
"""

import copy
from collections import deque

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from cqnas_lerobot import batch_layout as bl
from cqnas_lerobot.policy import c51, codec, losses
from cqnas_lerobot.policy.configuration_cqnas import CQNASConfig
from cqnas_lerobot.policy.dataset_labels import DatasetLabeller
from cqnas_lerobot.policy.networks import ConvEncoder, Critic, random_shift
from cqnas_lerobot.policy.temporal_ensemble import TemporalEnsembler

ACTING_STATE = ("_history", "_new_episode", "_chunk", "_chunk_step", "_ensembler")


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
        self.critic = Critic(img_dim, state_dim, self.action_dim, c.action_sequence, c.levels, c.bins,
                             self.atoms, c.feature_dim, c.hidden_dim, c.use_dueling, c.image_mlp_layers,
                             gru=c.critic == "action_sequence")  # fmt: skip
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        # Optimizer steps seen by update(): saved with the weights, so lerobot-train --resume goes on with
        # the target-update schedule (hard copies every N updates) where the checkpoint left it.
        self.register_buffer("update_count", torch.zeros((), dtype=torch.long))
        # torch.compile of the update's loss graph and of the greedy chunk (acting); eager by default.
        self._compute_losses = (
            torch.compile(self.compute_losses) if c.use_torch_compile else self.compute_losses
        )
        self._greedy_bins = torch.compile(self.greedy_bins) if c.use_torch_compile else self.greedy_bins
        self.register_buffer("support", c51.make_support(c.v_min, c.v_max, c.atoms), persistent=False)
        self.register_buffer("level_ids", torch.arange(c.levels), persistent=False)
        # Reward / terminal / demo labels of lerobot-train batches from the dataset metadata (labels.py's rule).
        self.labeller = DatasetLabeller(
            config.label_rule, config.horizon, dataset_meta, [bl.ACTION, *self.state_keys]
        )
        self._explore = False
        self.reset()

    # ----------------------------------------------------------------------------------------------- API
    def get_optim_params(self) -> list:
        return [p for n, p in self.named_parameters() if not n.startswith("critic_target.")]

    def exploration(self, enabled: bool = True) -> "CQNASPolicy":
        """Switch Gaussian exploration noise (std `exploration_std`) on executed actions. Off by default."""
        self._explore = enabled
        return self

    def reset(self) -> None:
        self._history: dict[str, deque] = {}
        self._new_episode: Tensor | None = None  # [B] envs whose next frame starts an episode
        self._chunk: Tensor | None = None  # open-loop: the plan [B, K, D] and the step each env is at
        self._chunk_step: Tensor | None = None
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

    @torch.no_grad()
    def update(self) -> None:
        """Polyak update of the target critic every `critic_target_update_freq` optimizer steps;
        lerobot-train calls it after every optimizer step."""
        self.update_count += 1
        if int(self.update_count) % self.config.critic_target_update_freq:
            return
        online = [p.data for p in self.critic.parameters()]
        target = [p.data for p in self.critic_target.parameters()]
        torch._foreach_lerp_(target, online, self.config.critic_target_tau)

    # ------------------------------------------------------------------------------------------- training
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """(loss, metrics as Python floats: one host sync per metric, after the whole graph has run)."""
        batch = self.label_rewards(batch)
        loss, metrics = self._compute_losses(batch)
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
                next_idx = self.greedy_bins(self.critic, self.critic.embed(next_img, next_state))
                next_prev = codec.previous_level_actions(next_idx.movedim(1, 0), cfg.bins).movedim(0, 1)
                t_logits = self.critic_target(
                    self.critic_target.embed(next_img, next_state), next_prev, self.level_ids
                )
                t_logits = gather_bins(t_logits, next_idx).float()  # [N, L, K, D, A]
            logits = self.critic(self.critic.embed(img, state), prev, self.level_ids).float()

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

        chosen = gather_bins(logits, idx)  # [N, L, K, D, A]
        if cfg.use_distributional:
            td = losses.td_cross_entropy(chosen, target)
            q = c51.expected_q(logits, self.support)  # [N, L, K, D, B]
        else:
            td = 0.5 * (chosen[..., 0] - target) ** 2
            q = logits[..., 0]
        critic_loss = losses.masked_mean(td, weight * has_target.view(-1, 1, 1, 1))

        info = {"td_loss": critic_loss.detach(), "demo_fraction": demo.mean()}
        loss = cfg.critic_lambda * critic_loss
        per_sample = weight.sum((1, 2, 3)).clamp(min=1.0)  # valid (level, step, dim) entries per sample
        if cfg.use_margin_loss:
            margin = (losses.margin_loss(q, idx, cfg.bc_margin) * weight).sum((1, 2, 3)) / per_sample
            margin = losses.masked_mean(margin, demo)
            loss = loss + cfg.bc_lambda * margin
            info["margin_loss"] = margin.detach()
        if cfg.use_dominance_loss:
            dominance = (losses.dominance_loss(logits, idx) * weight).sum((1, 2, 3)) / per_sample
            dominance = losses.masked_mean(dominance, demo)
            loss = loss + cfg.bc_lambda * dominance
            info["dominance_loss"] = dominance.detach()
        with torch.no_grad():
            q_chosen = c51.expected_q(chosen, self.support) if cfg.use_distributional else chosen[..., 0]
        info.update(q_mean=q_chosen.mean(), return_mean=returns.mean())
        return loss, info

    # --------------------------------------------------------------------------------------------- acting
    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Greedy action sequence [B, K, D] (normalised) for stacked, or single-frame, observations."""
        stacked = self._stack_observation(batch, push=False)
        return self._greedy_chunk(stacked)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], explore: bool | None = None, **kwargs) -> Tensor:
        """One action [B, D] per environment. `explore` overrides the `exploration()` switch for this call."""
        cfg = self.config
        stacked = self._stack_observation(batch, push=True)
        new_episode, self._new_episode = self._new_episode, None
        if cfg.execution == "open_loop":
            action = self._open_loop_step(stacked, new_episode)
        elif cfg.execution == "first_action":
            action = self._greedy_chunk(stacked)[:, 0]
        else:
            action = self._ensembler.update(self._greedy_chunk(stacked))
        if self._explore if explore is None else explore:
            action = (action + cfg.exploration_std * torch.randn_like(action)).clamp(-1.0, 1.0)
        return action

    def _open_loop_step(self, stacked: dict[str, Tensor], new_episode: Tensor | None) -> Tensor:
        """Run each env's K planned actions, then re-plan (every env on its own clock)."""
        k = self.config.action_sequence
        if self._chunk is None or self._chunk.shape[0] != len(next(iter(stacked.values()))):
            self._chunk = self._greedy_chunk(stacked)
            self._chunk_step = torch.zeros(len(self._chunk), dtype=torch.long, device=self._chunk.device)
        replan = self._chunk_step >= k
        if new_episode is not None:
            replan |= new_episode.to(replan.device)
        if replan.any():
            self._chunk = torch.where(replan[:, None, None], self._greedy_chunk(stacked), self._chunk)
            self._chunk_step = torch.where(replan, 0, self._chunk_step)
        action = self._chunk[torch.arange(len(self._chunk)), self._chunk_step]
        self._chunk_step = self._chunk_step + 1
        return action

    def _greedy_chunk(self, stacked: dict[str, Tensor]) -> Tensor:
        critic = self.critic_target if self.config.acting_critic == "target" else self.critic
        with self._autocast():
            img, state = self.observation_features(stacked, slice(0, self.config.frame_stack), augment=False)
            idx = self._greedy_bins(critic, critic.embed(img, state))
        return codec.decode(idx.movedim(1, 0), self.config.bins)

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
    def greedy_bins(self, critic: Critic, hws: list[Tensor]) -> Tensor:
        """Greedy coarse-to-fine bins [N, L, K, D]; a level whose bins are all within 1e-4 picks at random."""
        cfg = self.config
        n, k, d = hws[0].shape[0], cfg.action_sequence, self.action_dim
        prev = hws[0].new_zeros(n, 1, k, d, dtype=torch.float32)
        out = []
        for level in range(cfg.levels):
            logits = critic(hws, prev, self.level_ids[level : level + 1]).float()[:, 0]  # [N, K, D, B, A]
            q = c51.expected_q(logits, self.support) if cfg.use_distributional else logits[..., 0]
            best = q.argmax(-1)
            flat = (q.amax(-1) - q.amin(-1)) < 1e-4
            best = torch.where(flat, torch.randint_like(best, cfg.bins), best)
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


def gather_bins(logits: Tensor, idx: Tensor) -> Tensor:
    """logits [N, L, K, D, B, A], idx [N, L, K, D] -> [N, L, K, D, A]."""
    return logits.gather(-2, idx[..., None, None].expand(*idx.shape, 1, logits.shape[-1])).squeeze(-2)
