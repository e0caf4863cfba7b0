"""Configuration of the CQN-AS policy (coarse-to-fine Q-network with action sequences)."""

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.configs.types import FeatureType
from lerobot.optim import AdamWConfig

from cqnas_lerobot import batch_layout
from cqnas_lerobot.data.labels import LabelRule

BACKUPS = ("one_step", "n_step", "chunked")
CRITICS = ("action_sequence", "cqn")
ACTING_CRITICS = ("target", "online")
PADDED_STEPS = ("train", "mask")
EXECUTIONS = ("temporal_ensemble", "open_loop", "first_action")
EXPLORATION_NOISES = ("executed", "critic_sequence")
BC_SELECTIONS = ("argmax", "softmax")


@PreTrainedConfig.register_subclass("cqnas")
@dataclass
class CQNASConfig(PreTrainedConfig):
    """Configuration for CQNASPolicy. Defaults are the paper's (Seo & Abbeel 2024, BiGym pixel setting).

    Two critics: `critic="action_sequence"` (CQN-AS: per-step MLP + GRU over the K steps) and
    `critic="cqn"` (the CQN baseline, Seo et al. 2024, as the authors' C2FCriticNetwork: one MLP over
    features + previous-level action + level one-hot, no GRU, K = 1). `critic="action_sequence"` with
    `action_sequence=1` is the "no action sequence" ablation of CQN-AS, not CQN: it still runs the GRU.

    The parameters you will most likely change: `input_features` / `output_features` (set from the dataset),
    `frame_stack` (4 BiGym, 8 RLBench), `action_sequence` (16 BiGym, 4 RLBench / humanoid), `bc_margin`
    (0.01 RLBench, 0.1 BiGym), `action_margin` (0.2 RLBench), `backup` / `n_step`, `execution`, and for the
    state-only humanoid setting `use_dueling=False, use_distributional=False, hidden_dim=1024, n_step=3`.

    Args:
        frame_stack: Observations stacked on channels (images) / concatenated (state), S.
        action_sequence: Length K of the action sequence the critic evaluates (K = 1 with the default
            critic: the no-action-sequence ablation).
        levels: Coarse-to-fine levels L.
        bins: Bins B per level; the action resolution is 2 / B**L.
        atoms: C51 atoms (used when `use_distributional`).
        v_min, v_max: C51 support.
        use_distributional: C51 cross-entropy critic; False: scalar Q with MSE loss.
        use_dueling: Separate value and advantage streams (each a full network).
        feature_dim: Width of the image and state feature projections (Linear, LayerNorm, Tanh).
        hidden_dim: Width of the critic MLP and GRU (512 paper pixels, 1024 humanoid state runs).
        image_mlp_layers: [Linear 512, LN, SiLU] layers before the image projection (0 in the paper).
        image_size: Square size the encoder expects (>= 16); the preprocessor resizes every camera to it, so
            cameras of any size and aspect train unchanged (a 64x64 camera is resized to 84x84 by default).
        random_shift_pad: DrQ random-shift augmentation in pixels (0 disables); training only.
        gamma: Discount.
        backup: "one_step" (paper), "n_step" (R = n-step sum, bootstrap from s_{t+n}) or "chunked"
            (R = sum over the K steps, bootstrap from s_{t+K}, as Q-chunking).
        n_step: n of the "n_step" backup (3 in the paper's humanoid runs).
        critic_lambda: Weight of the TD cross-entropy (0.1).
        bc_lambda: Weight of each demo loss (1.0).
        bc_margin: Margin of the demo margin loss.
        use_margin_loss, use_dominance_loss: Switch the two demo losses (dominance needs C51).
        calql_weight: Cal-QL's calibrated push-down (0 = off): on demo samples, the weight of the hinge
            max(0, Q_best - G), Q_best the value of the critic's best bin at each level (given the demo's
            coarser bins; at the coarsest level the critic's own argmax) and G the demo's Monte-Carlo return
            from t (`mc_return`): the critic's own choice is not valued above what the demos achieved. On the
            campaign's state recipe the critic stays below the demos' returns and it never binds
            (results/campaign/bc_prior_notes.md).
        critic: "action_sequence" (CQN-AS) or "cqn" (the CQN baseline; needs action_sequence=1).
        critic_target_tau: Polyak rate of the target critic, applied in `update()` every
            `critic_target_update_freq` optimizer steps (tau 1 with freq 100: the paper's state recipe's
            hard copy every 100 updates).
        critic_target_update_freq: Optimizer steps between target updates (1: every step, the paper).
        acting_critic: Critic that acts (explores and evaluates): "target" (the authors' code) or "online".
        padded_steps: Sequence steps past the episode end (filled with the episode's last action): "train"
            (the authors' code: every loss covers all K steps, so heads k > 0 also learn where the reward
            is) or "mask" (left out of every loss; the campaign's runs were made with it).
        optimizer_lr, optimizer_weight_decay, optimizer_grad_clip_norm: AdamW preset (clip 0 = off).
        exploration_std: Std of the Gaussian exploration noise (normalised actions) when exploration is on.
        exploration_noise: Where that noise goes, with or without a BC prior: "executed" (the action sent to
            the env, after the execution mode; the authors' code) or "critic_sequence" (the critic's own greedy
            sequence before any choice or execution: with a BC prior IBRL's placement, the proposals unnoised).
        execution: How select_action runs sequences: "temporal_ensemble" (paper), "open_loop" (query every
            K steps, run the sequence), "first_action" (query every step, run a_t).
        temporal_ensemble_m: Ensemble weight exp(-m * i), i = 0 the oldest prediction.
        bc_policy_path: A frozen LeRobot BC policy (folder or hub id; ACT, or any policy with
            `predict_action_chunk` and one observation frame) whose chunk's first K actions are proposed to
            the critic, IBRL-style: the acting critic scores its own greedy sequence and the proposal, and
            the better one is executed; in the TD target the better of
            the greedy sequence and the proposal at s' is bootstrapped (`bc_in_target`). None: plain CQN-AS.
        bc_input_aliases: `<BC input key>=<dataset key>` for BC inputs the dataset names differently (a
            state-only ACT reads observation.environment_state: `observation.environment_state=observation.state`).
        bc_selection: "argmax" (the higher score; IBRL's default) or "softmax" (draw from softmax(beta * Q)).
        bc_softmax_beta: beta of the "softmax" selection (IBRL: 10).
        bc_preference: The proposal is taken unless the critic's own sequence scores higher by more than this
            (Q units), when acting and in the target; 0 is IBRL's plain comparison. The greedy sequence is a
            max over bins at every (level, step, dimension), so it outscores any one given sequence by the
            estimation noise alone; `bc_margin` (the gap the demo loss asks of demo bins) keeps BC's sequence
            where the critic cannot tell the two apart.
        bc_in_target: Also choose between the greedy sequence and the proposal at s' in the TD target (IBRL's
            bootstrap); False: the target bootstraps the greedy sequence only (the acting-only ablation).
        bc_samples: Chunks drawn from the BC policy per state (1 for a deterministic one such as LeRobot's ACT;
            more for a stochastic one such as Diffusion Policy: best-of-N as in Q-chunking), each a candidate.
        bc_perturbations: Perturbed copies of the BC chunk per state, each one more candidate: a local search
            around the user's policy (Gaussian noise of std `bc_perturbation_std` in the critic's space [-1, 1]).
        bc_box_radius: > 0: one more candidate, the critic's own coarse-to-fine search restricted at every
            level to the bins that meet the box [p - r, p + r] around the BC chunk p (a residual in the critic's
            action space). Every candidate is scored by the same critic call, when acting and in the target.
        choice_critics: Critics whose minimum score chooses among the candidates (IBRL's ensemble minimum):
            1 is the critic alone; E > 1 adds E - 1 critics (each initialised on its own, with its own target),
            trained by the same TD target and demo losses. Where the critic has seen little, independently
            initialised critics disagree and the minimum stays low, so an unseen sequence does not outscore the
            BC chunk by the max-over-bins bias alone. The coarse-to-fine search and the bootstrapped value stay
            the first critic's. Each extra critic costs about one more critic update.
        action_margin: Widens the action min/max stats by this fraction of the range on each side before
            MIN_MAX scaling to [-1, 1] (0 default, 0.2 RLBench).
        demo_from_episode_success, demo_success_key: Legacy, ignored (kept so that config.json files written
            before `success_from` existed still load): the labelling fields below decide.
        use_torch_compile: torch.compile the update's loss graph and the acting critic's greedy search
            (first calls compile for a minute or more; then faster, see bench/update_speed.py).
        use_bf16_autocast: Run the networks under bfloat16 autocast (large speed-up on CPUs with AMX and on
            GPUs); losses and the GRU state stay float32. Off by default: float32 is the reference.

    Reward and success labels under lerobot-train (cqnas_lerobot/data/labels.py; the same fields, names and
    rule as cqnas-train's `--dataset.*`, which cqnas-train copies here). lerobot-train gives the policy the
    dataset metadata (episode boundaries, per-episode stats); the policy labels each sample from it, so a
    dataset without reward or success columns trains unchanged:
        success_from: Which episodes are successful demonstrations (the demo flag of the margin / dominance
            losses). "auto": `success_key` if the dataset has it, else `reward_key` (as "reward"), else
            "all". "column": any `success_key` > 0. "reward": any `reward_key` > `success_threshold`.
            "all": every episode (teleoperated demos). "episodes": exactly `success_episodes`.
        success_episodes: Episode indices for success_from="episodes".
        success_threshold: Reward above which an episode is successful for success_from="reward".
        reward_from: "success": reward 1 at the last frame of a successful episode, 0 elsewhere (CQN-AS's
            sparse reward); "column": `reward_key` as stored (under lerobot-train it must be next.reward,
            the only reward column LeRobot windows). The last frame of a successful episode is terminal.
        success_key, reward_key: The columns success_from / reward_from read.
        require_demos: Refuse a dataset in which no episode is successful.
    """

    frame_stack: int = 4
    action_sequence: int = 16
    levels: int = 3
    bins: int = 5
    atoms: int = 51
    v_min: float = -2.0
    v_max: float = 2.0
    use_distributional: bool = True
    use_dueling: bool = True
    feature_dim: int = 64
    hidden_dim: int = 512
    image_mlp_layers: int = 0
    image_size: int = 84
    random_shift_pad: int = 4

    gamma: float = 0.99
    backup: str = "one_step"
    n_step: int = 3
    critic_lambda: float = 0.1
    bc_lambda: float = 1.0
    bc_margin: float = 0.01
    use_margin_loss: bool = True
    use_dominance_loss: bool = True
    calql_weight: float = 0.0
    critic_target_tau: float = 0.02
    critic: str = "action_sequence"
    critic_target_update_freq: int = 1
    acting_critic: str = "target"
    padded_steps: str = "train"

    optimizer_lr: float = 5e-5
    optimizer_weight_decay: float = 0.1
    optimizer_grad_clip_norm: float = 0.0

    exploration_std: float = 0.01
    exploration_noise: str = "executed"
    execution: str = "temporal_ensemble"
    temporal_ensemble_m: float = 0.01

    bc_policy_path: str | None = None
    bc_input_aliases: list[str] = field(default_factory=list)
    bc_selection: str = "argmax"
    bc_softmax_beta: float = 10.0
    bc_preference: float = 0.0
    bc_in_target: bool = True
    bc_samples: int = 1
    bc_perturbations: int = 0
    bc_perturbation_std: float = 0.1
    bc_box_radius: float = 0.0
    choice_critics: int = 1

    action_margin: float = 0.0
    demo_from_episode_success: bool = True
    demo_success_key: str = batch_layout.SUCCESS
    use_bf16_autocast: bool = False
    use_torch_compile: bool = False

    success_from: str = "auto"
    success_episodes: list[int] = field(default_factory=list)
    success_threshold: float = 0.0
    reward_from: str = "success"
    success_key: str = batch_layout.SUCCESS
    reward_key: str = batch_layout.REWARD
    require_demos: bool = True

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    def __post_init__(self):
        super().__post_init__()
        positive = (
            "frame_stack",
            "action_sequence",
            "levels",
            "bins",
            "hidden_dim",
            "feature_dim",
            "image_size",
        )
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"`{name}` must be >= 1, got {getattr(self, name)}.")
        if self.image_size < 16:
            raise ValueError(
                f"`image_size` must be >= 16 (the encoder halves it four times), got {self.image_size}."
            )
        if self.bins < 2:
            raise ValueError(f"`bins` must be >= 2 to discretise actions, got {self.bins}.")
        if self.use_distributional and (self.atoms < 2 or self.v_max <= self.v_min):
            raise ValueError(
                f"C51 needs `atoms` >= 2 and `v_max` > `v_min`, got {self.atoms}, [{self.v_min}, {self.v_max}]."
            )
        choices = {
            "backup": BACKUPS,
            "critic": CRITICS,
            "acting_critic": ACTING_CRITICS,
            "padded_steps": PADDED_STEPS,
            "execution": EXECUTIONS,
            "exploration_noise": EXPLORATION_NOISES,
            "bc_selection": BC_SELECTIONS,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"`{name}` must be one of {allowed}, got {getattr(self, name)!r}.")
        if self.backup == "n_step" and self.n_step < 1:
            raise ValueError(f"`n_step` must be >= 1 for backup='n_step', got {self.n_step}.")
        if self.critic == "cqn" and self.action_sequence != 1:
            raise ValueError(
                f"critic='cqn' evaluates single actions: set action_sequence=1 (got {self.action_sequence}), "
                "or critic='action_sequence' for CQN-AS."
            )
        if self.critic_target_update_freq < 1:
            raise ValueError(
                f"`critic_target_update_freq` must be >= 1, got {self.critic_target_update_freq}."
            )
        if not 0.0 < self.critic_target_tau <= 1.0:
            raise ValueError(f"`critic_target_tau` must be in (0, 1], got {self.critic_target_tau}.")
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"`gamma` must be in (0, 1], got {self.gamma}.")
        for name in ("action_margin", "random_shift_pad", "exploration_std", "bc_preference", "bc_perturbations",
                     "bc_perturbation_std", "bc_box_radius", "calql_weight"):  # fmt: skip
            if not getattr(self, name) >= 0:  # NaN too
                raise ValueError(f"`{name}` must be >= 0, got {getattr(self, name)}.")
        if not self.bc_samples >= 1:
            raise ValueError(f"`bc_samples` must be >= 1, got {self.bc_samples}.")
        if not self.choice_critics >= 1:
            raise ValueError(f"`choice_critics` must be >= 1, got {self.choice_critics}.")
        if self.choice_critics > 1 and not self.bc_policy_path:
            raise ValueError(
                f"`choice_critics={self.choice_critics}` scores the choice among a BC prior's candidates: set "
                "--policy.bc_policy_path, or leave choice_critics=1"
            )
        if self.bc_input_aliases:
            from cqnas_lerobot.policy.bc_prior import parse_aliases

            parse_aliases(self.bc_input_aliases)
        if self.use_dominance_loss and not self.use_distributional:
            self.use_dominance_loss = False  # the dominance loss compares return distributions: C51 only
        self.label_rule.check("--policy.")
        if self.normalization_mapping.get("ACTION") is not NormalizationMode.MIN_MAX:
            raise ValueError(
                "CQN-AS discretises actions in [-1, 1]: keep normalization_mapping ACTION=MIN_MAX."
            )

    @property
    def label_rule(self) -> LabelRule:
        return LabelRule.of(self)

    @property
    def horizon(self) -> int:
        """Bootstrap horizon H: 1 (one_step), n (n_step) or K (chunked)."""
        return {"one_step": 1, "n_step": self.n_step, "chunked": self.action_sequence}[self.backup]

    @property
    def observation_delta_indices(self) -> list[int]:
        return batch_layout.observation_delta_indices(self.frame_stack, self.horizon)

    @property
    def action_delta_indices(self) -> list[int]:
        return batch_layout.action_delta_indices(self.action_sequence)

    @property
    def reward_delta_indices(self) -> list[int]:
        return batch_layout.reward_delta_indices(self.horizon)

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        action = self.action_feature
        if action is None or len(action.shape) != 1:
            raise ValueError(
                "CQN-AS needs output_features['action'] of shape (D,): add an `action` feature to the dataset."
            )
        if self.robot_state_feature is None and not self.image_features:
            raise ValueError(
                "CQN-AS needs `observation.state` or `observation.images.<cam>` in input_features."
            )
        for key, ft in self.image_features.items():
            if len(ft.shape) != 3 or ft.shape[0] != 3:
                raise ValueError(
                    f"Image feature `{key}` must be (3, H, W) channels-first, got {tuple(ft.shape)}."
                )
        for key, ft in self.input_features.items():
            if ft.type in (FeatureType.STATE, FeatureType.ENV) and len(ft.shape) != 1:
                raise ValueError(
                    f"State feature `{key}` must be 1-D, got {tuple(ft.shape)}: flatten it in the dataset."
                )
