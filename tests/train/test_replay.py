import numpy as np
import pytest

from cqnas_lerobot.data.sampler import EpisodeBuffer
from cqnas_lerobot.train.replay import ReplayMixer, buffer_arrays, buffer_from_arrays, empty_like


def make_buffer(lengths, demo, offset=0.0, images=True):
    n = int(sum(lengths))
    frames = np.arange(n, dtype=np.float32) + offset
    return EpisodeBuffer.from_arrays(
        2,
        3,
        1,
        actions=np.repeat(frames[:, None], 4, 1),
        rewards=np.zeros(n, np.float32),
        episode_lengths=np.asarray(lengths),
        demo=np.asarray(demo),
        states=np.repeat(frames[:, None], 5, 1),
        images={"observation.images.cam": np.full((n, 3, 8, 8), 7, np.uint8)} if images else None,
    )


def test_buffer_round_trip_keeps_every_frame_once():
    offline = make_buffer([4, 6], [True, False])
    online = empty_like(offline)
    rng = np.random.default_rng(0)
    for length, success in [(3, False), (5, True)]:
        online.append_episode(
            actions=rng.normal(size=(length, 4)),
            rewards=np.eye(length)[-1] * success,
            states=rng.normal(size=(length, 5)),
            images={"observation.images.cam": rng.integers(0, 255, (length, 3, 8, 8), dtype=np.uint8)},
            demo=success,
            dones=np.eye(length, dtype=bool)[-1] & success,
            final_frame=None if success else {"observation.state": np.ones(5), "observation.images.cam": np.ones((3, 8, 8), np.uint8)},
        )  # fmt: skip
    arrays = buffer_arrays(online)
    assert arrays["image:observation.images.cam"].shape == (9, 3, 8, 8)  # 8 frames + 1 final obs, once each
    restored = buffer_from_arrays(offline, arrays)
    assert restored.num_frames == 8 and restored.num_episodes == 2 and restored.num_demo_episodes == 1
    t = online.frames
    a, b = online.gather(t), restored.gather(t)
    for key in a:
        np.testing.assert_array_equal(a[key].numpy(), b[key].numpy(), err_msg=key)
    # and it keeps growing after a restore
    restored.append_episode(
        actions=np.zeros((2, 4)),
        rewards=np.zeros(2),
        states=np.zeros((2, 5)),
        images={"observation.images.cam": np.zeros((2, 3, 8, 8), np.uint8)},
    )
    assert restored.num_frames == 10


def test_mixer_half_all_data_half_demo_pool():
    offline = make_buffer([50, 50], [True, False], images=False)  # demo frames 0..49 (values < 50)
    online = empty_like(offline)
    online.append_episode(actions=np.full((100, 4), 1000.0), rewards=np.zeros(100), states=np.zeros((100, 5)))
    online.append_episode(
        actions=np.full((100, 4), 2000.0), rewards=np.eye(100)[-1], states=np.zeros((100, 5)), demo=True
    )
    mixer = ReplayMixer(offline, online)
    rng = np.random.default_rng(0)
    first = np.concatenate([mixer.sample(256, rng)["action"][:256, 0, 0].numpy() for _ in range(20)])
    second = np.concatenate([mixer.sample(256, rng)["action"][256:, 0, 0].numpy() for _ in range(20)])
    demo_second = np.concatenate([mixer.sample(256, rng)["demo"][256:].numpy() for _ in range(5)])
    assert demo_second.all()
    # all-data half: offline 100 frames, online 200 -> 1/3 offline
    assert abs((first < 1000).mean() - 1 / 3) < 0.03
    # demo half: 50 offline demo frames vs. 100 relabelled online frames -> 1/3 offline demo, none failed
    assert abs((second < 50).mean() - 1 / 3) < 0.03
    assert not ((second >= 50) & (second < 1000)).any() and not (second == 1000).any()


def test_mixer_without_any_demo_says_so():
    offline = make_buffer([5], [False], images=False)
    with pytest.raises(RuntimeError, match="no demo"):
        ReplayMixer(offline, empty_like(offline)).sample(4, np.random.default_rng(0))
