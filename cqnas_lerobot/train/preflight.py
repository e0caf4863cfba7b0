"""Before any training: do the dataset, the policy and the env agree on keys, shapes and cameras?

A mismatch otherwise surfaces only at the first evaluation, after the whole offline phase (a 39-dim state
against an env giving 4, a camera the MuJoCo model lacks, a normaliser sized for another state). The
dataset side is read from its meta/info.json (no frame is decoded), the policy side from its config, the env
side from one real reset of the evaluation env (seconds: a config's `features` cannot know which cameras a
MuJoCo model has, nor what an env plugin really returns). Each refusal is one line naming both shapes and
the flag to change.
"""

from __future__ import annotations

import logging

import numpy as np
from lerobot.configs import FeatureType, PolicyFeature

from cqnas_lerobot import action_range
from cqnas_lerobot.batch_layout import ACTION, OBS_STATE, is_image_key
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import OfflineData, resolve_camera_key

log = logging.getLogger(__name__)


class FeatureMismatchError(ValueError):
    """Dataset, policy and env disagree; the message names both sides and the fix."""


def dataset_schema(cfg: DatasetConfig) -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]] | None:
    """The policy features the loader will produce, from the dataset's metadata alone (milliseconds).

    None when the metadata cannot be read or does not fit `cfg`: load_dataset then says why, in its words.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    try:
        meta = LeRobotDatasetMetadata(cfg.repo_id, root=cfg.root)
        features = meta.features
        inputs = {}
        if cfg.state_key is not None:
            inputs[OBS_STATE] = PolicyFeature(FeatureType.STATE, tuple(features[cfg.state_key]["shape"]))
        if cfg.camera_keys is None:
            cameras = [k for k in meta.camera_keys if k not in meta.depth_keys]
        else:
            cameras = [resolve_camera_key(c) for c in cfg.camera_keys]
        for cam in cameras:
            shape = tuple(int(s) for s in features[cam]["shape"])
            chw = (features[cam].get("names") or [])[:1] == ["channels"]
            hw = cfg.image_hw or (shape[1:] if chw else shape[:2])
            inputs[cam] = PolicyFeature(FeatureType.VISUAL, (3, *hw))
        outputs = {ACTION: PolicyFeature(FeatureType.ACTION, tuple(features[cfg.action_key]["shape"]))}
    except Exception:  # noqa: BLE001 - the loader reports a broken or mismatched dataset itself
        return None
    return inputs, outputs


def dataset_features(data: OfflineData) -> tuple[dict, dict]:
    """Policy input/output features of the loaded dataset, as lerobot-train derives them."""
    inputs = {}
    if data.states is not None:
        inputs[OBS_STATE] = PolicyFeature(type=FeatureType.STATE, shape=tuple(data.states.shape[1:]))
    for key, frames in data.images.items():
        inputs[key] = PolicyFeature(type=FeatureType.VISUAL, shape=tuple(frames.shape[1:]))
    return inputs, {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=tuple(data.actions.shape[1:]))}


def _shapes(features: dict[str, PolicyFeature]) -> str:
    return ", ".join(f"{k} {tuple(f.shape)}" for k, f in sorted(features.items())) or "nothing"


def check_policy_matches_dataset(policy_cfg, inputs: dict, outputs: dict) -> None:
    """A policy from `--policy.path` (or a config with features) must read what the dataset holds."""
    source = f"--policy.path={policy_cfg.pretrained_path}" if policy_cfg.pretrained_path else "the policy"
    fix = "fine-tune it on a dataset with the same keys and shapes, or start anew with --policy.type=cqnas"
    want = {**policy_cfg.input_features, **policy_cfg.output_features}
    have = {**inputs, **outputs}
    if set(want) != set(have):
        raise FeatureMismatchError(
            f"{source} reads {_shapes(want)} but the dataset gives {_shapes(have)}: {fix} "
            f"(or pick the dataset's keys with --dataset.state_key / --dataset.camera_keys)"
        )
    for key, ft in want.items():
        same = ft.shape[:1] == have[key].shape[:1] if is_image_key(key) else ft.shape == have[key].shape
        if not same:  # camera sizes may differ: the policy's processor resizes
            raise FeatureMismatchError(
                f"{key}: {source} has shape {tuple(ft.shape)}, the dataset {tuple(have[key].shape)}: {fix}"
            )


def _env_name(env_cfg) -> str:
    return f"--env.type={env_cfg.type} --env.task={env_cfg.task}"


def _state_hint(env_cfg, want: tuple) -> str:
    if env_cfg.type == "cqnas_metaworld":
        from cqnas_lerobot.envs.metaworld_env import STATE_TYPES

        match = [name for name, dim in STATE_TYPES.items() if (dim,) == tuple(want)]
        if match:
            return f"set --env.state_type={match[0]}"
        return f"--env.state_type gives {', '.join(f'{n}: {d}' for n, d in STATE_TYPES.items())}"
    return f"set the env's options (cqnas-train --env.type={env_cfg.type} --help)"


def _camera_hint(env_cfg, cameras: list[str]) -> str:
    names = [c.removeprefix("observation.images.") for c in cameras]
    if env_cfg.type == "cqnas_metaworld":
        if cameras == ["observation.image"]:
            return "set --env.pixels_as_dict=false (one camera as observation.image)"
        return f"set --env.cameras=[{','.join(names)}] --env.obs_type=pixels_agent_pos"
    if env_cfg.type == "metaworld":
        return (
            "LeRobot's metaworld env gives one camera as observation.image: make the dataset with "
            "`cqnas-datagen --lerobot_format=true`"
        )
    return f"set the env's camera options (cqnas-train --env.type={env_cfg.type} --help)"


def probe_env_features(envs, observe, seed: int) -> dict[str, tuple[int, ...]]:
    """One reset of the (evaluation) env: the shapes, per env, of what the policy would be given."""
    obs, _ = envs.reset(seed=seed)
    batch = observe(obs, getattr(envs, "tasks", None))
    shapes = {k: tuple(v.shape[1:]) for k, v in batch.items() if hasattr(v, "shape") and v.ndim >= 1}
    shapes[ACTION] = tuple(envs.single_action_space.shape)
    return shapes


def check_env_matches(env_cfg, env_shapes: dict, inputs: dict, outputs: dict) -> None:
    """Every key the policy reads comes from the env with the dataset's shape; the action sizes agree."""
    env = _env_name(env_cfg)
    given = ", ".join(f"{k} {s}" for k, s in sorted(env_shapes.items()) if k != ACTION)
    missing_cams = [k for k in inputs if is_image_key(k) and k not in env_shapes]
    if missing_cams:
        raise FeatureMismatchError(
            f"the dataset's camera {', '.join(missing_cams)} is not given by the env ({env} gives {given}): "
            f"{_camera_hint(env_cfg, [k for k in inputs if is_image_key(k)])}, or choose the dataset's "
            f"cameras with --dataset.camera_keys"
        )
    if OBS_STATE in inputs:
        want = tuple(inputs[OBS_STATE].shape)
        if OBS_STATE not in env_shapes:
            raise FeatureMismatchError(
                f"the dataset's observation.state {want} is not given by the env ({env} gives {given}): set "
                f"--env.obs_type to one with the state (e.g. pixels_agent_pos), or train on pixels only with "
                f"--dataset.state_key=null"
            )
        if env_shapes[OBS_STATE] != want:
            raise FeatureMismatchError(
                f"observation.state: the dataset has shape {want}, the env ({env}) gives "
                f"{env_shapes[OBS_STATE]}: {_state_hint(env_cfg, want)}, or use a dataset whose state "
                f"matches the env's"
            )
    for key in inputs:
        if is_image_key(key) and env_shapes[key][:1] != (3,):
            raise FeatureMismatchError(
                f"{key}: the env ({env}) gives frames of shape {env_shapes[key]}, an RGB camera (3, h, w) is "
                f"needed: drop it with --dataset.camera_keys"
            )
    want_action, env_action = tuple(outputs[ACTION].shape), env_shapes[ACTION]
    if want_action != env_action:
        raise FeatureMismatchError(
            f"action: the dataset's actions have shape {want_action}, the env ({env}) takes {env_action}: "
            f"choose the env the dataset was recorded in (--env.type / --env.task)"
        )
    unread = sorted(k for k in env_shapes if k not in inputs and k != ACTION and k.startswith("observation."))
    if unread:
        log.warning("the env gives %s, which the policy does not read (it is computed and dropped)", unread)


def check_env(env_cfg, make_envs, observe, seed: int, inputs: dict, outputs: dict):
    """Build the evaluation env (`make_envs()`), reset it once and check it against the dataset; returns
    it for the evaluations. A failing build or reset (a camera the model lacks, a missing package) is
    refused in one line too."""
    envs = None
    try:
        envs = make_envs()
        shapes = probe_env_features(envs, observe, seed)
    except Exception as e:  # noqa: BLE001 - re-raised as one line with the fix
        if envs is not None:
            envs.close()
        first = (str(e).strip().splitlines() or [type(e).__name__])[0].rstrip(".")
        raise FeatureMismatchError(
            f"the env ({_env_name(env_cfg)}) fails at its first reset: {type(e).__name__}: {first}: fix the "
            f"--env.* options (cqnas-train --env.type={env_cfg.type} --help)"
        ) from e
    try:
        check_env_matches(env_cfg, shapes, inputs, outputs)
    except FeatureMismatchError:
        envs.close()
        raise
    return envs


def dataset_action_range(cfg: DatasetConfig, data: OfflineData | None = None):
    """(min, max) per action dimension as training will see it: the dataset's stats (meta/stats.json, read
    before any frame is decoded) or the loaded actions, after `--dataset.rescale_actions`. None: unknown."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    if data is not None:
        rng = action_range.stats_range(data.meta_stats.get(cfg.action_key))
        return rng or (data.actions.min(0), data.actions.max(0))
    try:
        rng = action_range.stats_range(
            LeRobotDatasetMetadata(cfg.repo_id, root=cfg.root).stats.get(cfg.action_key)
        )
    except Exception:  # noqa: BLE001 - the loader reports an unreadable dataset itself
        return None
    if rng is not None and cfg.rescale_actions is not None:
        return tuple(np.full_like(rng[0], v) for v in cfg.rescale_actions)
    return rng


def check_action_range(cfg: DatasetConfig, env_cfg, envs, data: OfflineData | None = None) -> None:
    """The dataset's actions must lie in the env's action box (one line naming both and the fix); the
    envs are closed when refused."""
    if (rng := dataset_action_range(cfg, data)) is None:
        return
    try:
        action_range.check_against_box(*rng, envs.single_action_space, _env_name(env_cfg), env_cfg.type)
    except action_range.ActionRangeError:
        envs.close()
        raise
