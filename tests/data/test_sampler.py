"""EpisodeBuffer windows against a brute-force loop and against LeRobotDataset with delta_timestamps."""

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from cqnas_lerobot.batch_layout import action_delta_indices, observation_delta_indices, reward_delta_indices
from cqnas_lerobot.data.dataset_config import DatasetConfig
from cqnas_lerobot.data.loader import load_dataset
from cqnas_lerobot.data.sampler import EpisodeBuffer

CAM = "observation.images.wrist"


def brute_force_item(episodes, t_ep, t_frame, S, K, H):
    """One item by a plain loop over offsets, LeRobot's clamping rule."""
    ep = episodes[t_ep]
    L = len(ep["actions"])

    def window(offsets, arr):
        idx = [min(max(t_frame + o, 0), L - 1) for o in offsets]
        pad = [not (0 <= t_frame + o < L) for o in offsets]
        return arr[idx], np.array(pad)

    obs_off = range(-(S - 1), H + 1)
    item = {}
    item["observation.state"], item["observation.state_is_pad"] = window(obs_off, ep["states"])
    item[CAM], item[CAM + "_is_pad"] = window(obs_off, ep["images"])
    item["action"], item["action_is_pad"] = window(range(K), ep["actions"])
    item["next.reward"], item["next.reward_is_pad"] = window(range(H), ep["rewards"])
    item["demo"] = np.array(ep["demo"])
    item["episode_index"] = np.array(ep["index"])
    return item


def random_episodes(rng, n=7):
    eps = []
    for e in range(n):
        L = int(rng.integers(2, 25))
        eps.append(
            {
                "actions": rng.normal(size=(L, 3)).astype(np.float32),
                "rewards": rng.random(L).astype(np.float32),
                "states": rng.normal(size=(L, 5)).astype(np.float32),
                "images": rng.integers(0, 255, (L, 3, 6, 5), dtype=np.uint8),
                "demo": bool(e % 2),
                "index": 10 + e,
            }
        )
    return eps


@pytest.mark.parametrize("S,K,H", [(1, 1, 1), (4, 16, 16), (3, 5, 2)])
def test_windows_match_brute_force(S, K, H):
    rng = np.random.default_rng(S * 100 + K)
    eps = random_episodes(rng)
    buf = EpisodeBuffer(S, K, H, action_dim=3, state_dim=5, image_shapes={CAM: (3, 6, 5)}, capacity=4)
    for ep in eps:  # capacity 4 forces several reallocations
        buf.append_episode(
            ep["actions"],
            ep["rewards"],
            states=ep["states"],
            images={CAM: ep["images"]},
            demo=ep["demo"],
            episode_index=ep["index"],
        )
    lengths = [len(e["actions"]) for e in eps]
    starts = np.cumsum([0, *lengths[:-1]])
    t = rng.integers(0, buf.num_frames, 64)
    batch = buf.gather(t)
    T = S + H
    assert (
        batch["observation.state"].shape == (64, T, 5) and batch["observation.state"].dtype == torch.float32
    )
    assert batch[CAM].shape == (64, T, 3, 6, 5) and batch[CAM].dtype == torch.uint8
    assert batch["action"].shape == (64, K, 3) and batch["next.reward"].shape == (64, H)
    assert batch["demo"].dtype == torch.bool and batch["episode_index"].dtype == torch.int64
    for b, ti in enumerate(t):
        e = int(np.searchsorted(starts, ti, side="right") - 1)
        ref = brute_force_item(eps, e, int(ti - starts[e]), S, K, H)
        for key, val in ref.items():
            np.testing.assert_array_equal(batch[key][b].numpy(), val, err_msg=key)


def test_demo_sampling_and_relabel():
    rng = np.random.default_rng(0)
    eps = random_episodes(rng, 6)
    buf = EpisodeBuffer(2, 3, 3, action_dim=3, state_dim=5, image_shapes={CAM: (3, 6, 5)})
    ids = [
        buf.append_episode(
            e["actions"], e["rewards"], states=e["states"], images={CAM: e["images"]}, demo=e["demo"]
        )
        for e in eps
    ]
    demo_eps = {i for i, e in zip(ids, eps, strict=True) if e["demo"]}
    batch = buf.sample(512, rng, demo_only=True)
    assert batch["demo"].all() and set(batch["episode_index"].tolist()) == demo_eps
    assert (~buf.sample(512, rng)["demo"]).any()
    buf.set_demo(ids[0])  # an online success relabelled as a demo
    assert ids[0] in set(buf.sample(2048, rng, demo_only=True)["episode_index"].tolist())


def test_state_only_buffer_and_errors():
    buf = EpisodeBuffer(2, 2, 1, action_dim=2, state_dim=1)
    with pytest.raises(RuntimeError, match="empty"):
        buf.sample(4, np.random.default_rng(0))
    buf.append_episode(np.zeros((3, 2)), np.zeros(3), states=np.arange(3.0)[:, None])
    with pytest.raises(RuntimeError, match="no demo"):
        buf.sample(4, np.random.default_rng(0), demo_only=True)
    with pytest.raises(ValueError, match="images"):
        buf.append_episode(
            np.zeros((3, 2)),
            np.zeros(3),
            states=np.zeros((3, 1)),
            images={CAM: np.zeros((3, 3, 2, 2), np.uint8)},
        )
    batch = buf.gather(np.array([0, 2]))
    assert set(batch) == {
        "observation.state",
        "observation.state_is_pad",
        "action",
        "action_is_pad",
        "next.reward",
        "next.reward_is_pad",
        "demo",
        "terminal",
        "episode_index",
    }
    np.testing.assert_array_equal(batch["observation.state"][:, :, 0].numpy(), [[0, 0, 1], [1, 2, 2]])
    np.testing.assert_array_equal(batch["observation.state_is_pad"].numpy(), [[1, 0, 0], [0, 0, 1]])


@pytest.mark.parametrize("fixture", ["wrist_video_dataset", "reward_dataset"])
def test_matches_lerobot_delta_timestamps(fixture, request):
    root = request.getfixturevalue(fixture)
    S, K, H = 3, 4, 2
    with_reward = fixture == "reward_dataset"
    cfg = DatasetConfig(repo_id="test/ds", root=str(root), reward_from="column" if with_reward else "success")
    data = load_dataset(cfg)
    buf = data.to_buffer(S, K, H)
    fps = data.fps
    delta = {
        "observation.state": [d / fps for d in observation_delta_indices(S, H)],
        CAM: [d / fps for d in observation_delta_indices(S, H)],
        "action": [d / fps for d in action_delta_indices(K)],
    }
    if with_reward:
        delta["next.reward"] = [d / fps for d in reward_delta_indices(H)]
    ref_ds = LeRobotDataset("test/ds", root=root, delta_timestamps=delta, return_uint8=True)
    n = buf.num_frames
    idx = np.array([0, 1, n // 2, n - 2, n - 1, 6, 7])  # episode starts/ends included
    batch = buf.gather(idx)
    for b, i in enumerate(idx):
        item = ref_ds[int(i)]
        for key in [*delta, *(k + "_is_pad" for k in delta)]:
            ours, ref = batch[key][b], item[key]
            if key == CAM:  # PNG frames come back as float in [0, 1]; video frames as uint8
                ref = (ref * 255).round().to(torch.uint8) if ref.dtype.is_floating_point else ref
            torch.testing.assert_close(ours, ref.to(ours.dtype), rtol=0, atol=0, msg=key)
        assert batch["episode_index"][b] == item["episode_index"]


def test_final_observation_extends_observation_windows_only():
    """A truncated episode's final observation: observation windows reach it, action/reward windows stop at
    the last frame, and it is never sampled as a frame of its own."""
    S, K, H = 2, 3, 2
    buf = EpisodeBuffer(S, K, H, action_dim=1, state_dim=1, image_shapes={CAM: (3, 2, 2)})
    for length, final in [(4, True), (3, False), (2, True)]:
        buf.append_episode(
            np.arange(length, dtype=np.float32)[:, None], np.zeros(length), states=np.arange(length)[:, None],
            images={CAM: np.full((length, 3, 2, 2), 1, np.uint8)},
            final_frame={"observation.state": np.array([99.0]), CAM: np.full((3, 2, 2), 9, np.uint8)} if final else None,
        )  # fmt: skip
    assert buf.num_frames == 9 and len(buf.frames) == 9
    rng = np.random.default_rng(0)
    for mode in ("frames", "episodes"):
        t = buf.sample_indices(4096, rng, sampling=mode)
        assert set(t.tolist()) == set(buf.frames.tolist())  # never the final-observation rows (4 and 10)
    batch = buf.gather(np.array([3, 7]))  # the last frame of a truncated episode (final obs) / of a cut one
    assert batch["observation.state"][0, :, 0].tolist() == [2.0, 3.0, 99.0, 99.0]
    assert batch["observation.state_is_pad"][0].tolist() == [False, False, False, True]
    assert batch[CAM][0, 2].max() == 9 and batch[CAM + "_is_pad"][0].tolist() == [False, False, False, True]
    assert batch["observation.state"][1, :, 0].tolist() == [1.0, 2.0, 2.0, 2.0]
    assert batch["observation.state_is_pad"][1].tolist() == [False, False, True, True]
    assert batch["action"][0, :, 0].tolist() == [3.0, 3.0, 3.0] and batch["action_is_pad"][0].tolist() == [
        False,
        True,
        True,
    ]


def test_episode_sampling_weighs_episodes_equally():
    buf = EpisodeBuffer(1, 1, 1, action_dim=1, state_dim=1)
    for length, demo in [(10, True), (90, False), (30, True)]:
        buf.append_episode(np.zeros((length, 1)), np.zeros(length), states=np.zeros((length, 1)), demo=demo)
    rng = np.random.default_rng(0)
    ep = buf.gather(buf.sample_indices(30000, rng, sampling="episodes"))["episode_index"].numpy()
    assert np.allclose(np.bincount(ep, minlength=3) / len(ep), 1 / 3, atol=0.02)
    ep = buf.gather(buf.sample_indices(30000, rng, sampling="frames"))["episode_index"].numpy()
    assert np.allclose(np.bincount(ep, minlength=3) / len(ep), [10 / 130, 90 / 130, 30 / 130], atol=0.02)
    ep = buf.gather(buf.sample_indices(30000, rng, demo_only=True, sampling="episodes"))[
        "episode_index"
    ].numpy()
    assert np.allclose(np.bincount(ep, minlength=3) / len(ep), [0.5, 0, 0.5], atol=0.02)


@pytest.mark.parametrize("S,K,H,final", [(1, 4, 3, False), (3, 5, 2, True)])
def test_side_columns_handed_out_at_the_bootstrap_observation(S, K, H, final):
    """A side column's entry of item t is the one stored for o_{t+H} (clamped into the episode like the
    observation, reaching a stored final observation), whether appended per episode or set on adopted arrays."""
    rng = np.random.default_rng(S)
    eps = random_episodes(rng)
    buf = EpisodeBuffer(S, K, H, action_dim=3, state_dim=5, capacity=4)
    rows = []
    for ep in eps:
        n_rows = len(ep["actions"]) + final
        proposals = rng.normal(size=(n_rows, K, 3)).astype(np.float32)
        rows.append(proposals)
        final_frame = {"observation.state": rng.normal(size=5).astype(np.float32)} if final else None
        buf.append_episode(ep["actions"], ep["rewards"], states=ep["states"], final_frame=final_frame,
                           side={"bc_proposal": proposals})  # fmt: skip
    t = buf.sample_indices(64, rng)
    batch = buf.gather(t)
    for i, flat in enumerate(t.tolist()):
        ep = int(buf._frame_episode[flat])
        frame = flat - buf._ep_start[ep]
        last_row = len(rows[ep]) - 1  # the final observation when stored, else the last frame
        np.testing.assert_array_equal(batch["bc_proposal"][i].numpy(), rows[ep][min(frame + H, last_row)])
    adopted = EpisodeBuffer.from_arrays(S, K, H, actions=buf._actions[: buf._n], rewards=buf._rewards[: buf._n],
                                        episode_lengths=np.array(buf._ep_length), demo=np.array(buf._ep_demo),
                                        final_frame=np.array(buf._ep_final), states=buf._states[: buf._n],
                                        side={"bc_proposal": np.concatenate(rows)})  # fmt: skip
    torch.testing.assert_close(adopted.gather(t)["bc_proposal"], batch["bc_proposal"])
    with pytest.raises(ValueError, match=r"side columns \[\] != the buffer's \['bc_proposal'\]"):
        buf.append_episode(eps[0]["actions"], eps[0]["rewards"], states=eps[0]["states"])


@pytest.mark.parametrize("final", [False, True])
def test_mc_return_matches_a_loop_over_each_episode(final):
    """With return_gamma set, item t carries sum_i gamma^i r_{t+i} to its episode's end, also for episodes
    appended after the first samples (the cache extends) and on a buffer adopted from arrays."""
    rng, gamma = np.random.default_rng(3), 0.9
    eps = random_episodes(rng)
    buf = EpisodeBuffer(2, 3, 2, action_dim=3, state_dim=5, capacity=4)
    buf.return_gamma = gamma

    def check(buffer, n_episodes):
        t = buffer.sample_indices(200, rng)
        got = buffer.gather(t)["mc_return"].numpy()
        for i, flat in enumerate(t.tolist()):
            ep = int(buffer._frame_episode[flat])
            assert ep < n_episodes
            rewards = eps[ep]["rewards"][flat - buffer._ep_start[ep] :]
            assert got[i] == pytest.approx(sum(gamma**j * r for j, r in enumerate(rewards)), rel=1e-5)

    for e, ep in enumerate(eps):
        final_frame = {"observation.state": rng.normal(size=5).astype(np.float32)} if final else None
        buf.append_episode(ep["actions"], ep["rewards"], states=ep["states"], final_frame=final_frame)
        if e in (2, len(eps) - 1):
            check(buf, e + 1)
    adopted = EpisodeBuffer.from_arrays(2, 3, 2, actions=buf._actions[: buf._n], rewards=buf._rewards[: buf._n],
                                        episode_lengths=np.array(buf._ep_length), demo=np.array(buf._ep_demo),
                                        final_frame=np.array(buf._ep_final), states=buf._states[: buf._n])  # fmt: skip
    adopted.return_gamma = gamma
    check(adopted, len(eps))
    adopted.return_gamma = None  # without a discount no window carries it
    assert "mc_return" not in adopted.gather(np.arange(3))
