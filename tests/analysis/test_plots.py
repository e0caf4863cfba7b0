"""Every figure function draws what it is given (panels, lines, bars) on small hand-made inputs."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from analysis_factory import make_data  # noqa: E402

from cqnas_lerobot.analysis import plots  # noqa: E402
from cqnas_lerobot.analysis.critic_probe import load_policy, probe_episode  # noqa: E402
from cqnas_lerobot.analysis.curves import Curve, aggregate_curves  # noqa: E402
from cqnas_lerobot.analysis.episodes import episode_table  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def datasets():
    clean = make_data([12, 9, 10], seed=0)
    noisy = make_data([11, 10], seed=1)
    noisy.images = {"observation.images.cam": np.zeros((noisy.num_frames, 3, 8, 8), np.uint8)}
    return {"clean": clean, "noisy": noisy}


def test_dataset_figures(datasets, tmp_path):
    tables = {k: episode_table(d) for k, d in datasets.items()}
    fig = plots.plot_episodes(tables)
    assert fig.axes[0].get_title().startswith("clean (67% success)")
    assert len(fig.axes) == 5 * 2 and len(fig.axes[0].patches) == 3  # metrics x datasets; a bar per episode
    fig = plots.plot_presets(tables)
    assert len(fig.axes) == 6 and [p.get_height() for p in fig.axes[-1].patches] == pytest.approx(
        [2 / 3, 0.5]
    )
    fig = plots.plot_spectra(datasets)
    assert [line.get_label() for line in fig.axes[0].get_lines()[:2]] == ["clean", "noisy"]
    path = plots.save_figure(fig, tmp_path / "figs", "spectra")
    assert path.is_file() and path.stat().st_size > 1000 and plots.save_figure(fig, None, "x") is None


def test_episode_figures(datasets):
    fig = plots.plot_frame_strip(datasets["noisy"], episode=11, n_frames=4)
    assert len(fig.axes) == 4 and fig.axes[0].get_ylabel() == "cam"
    with pytest.raises(ValueError, match="no camera"):
        plots.plot_frame_strip(datasets["clean"], episode=10)
    with pytest.raises(ValueError, match="episode 99"):
        plots.plot_frame_strip(datasets["noisy"], episode=99)
    fig = plots.plot_action_traces(datasets, episode=11)
    assert len(fig.axes) == 4
    lengths = [len(line.get_ydata()) for line in fig.axes[0].get_lines()]
    assert lengths == [9, 10]  # episode 11 of each dataset
    np.testing.assert_allclose(fig.axes[2].get_lines()[0].get_ydata(), datasets["clean"].actions[12:21, 2])


def test_critic_and_curve_figures(datasets, policy_dir):
    policy, pre = load_policy(policy_dir)
    probe = probe_episode(policy, pre, datasets["clean"], 10)
    fig = plots.plot_critic_probe(probe, title="x: ")
    assert fig.axes[0].get_title().startswith("x: expected Q")
    np.testing.assert_allclose(fig.axes[1].get_lines()[0].get_ydata(), probe.q_demo[:, 0])
    tables = {k: episode_table(d) for k, d in datasets.items()}
    joined = {k: t.assign(decided_disagree_fraction=0.5) for k, t in tables.items()}
    assert len(plots.plot_probe_vs_noise(joined).axes[0].collections) == 2

    curves = [Curve(np.array([0.0, 5.0, 10.0]), np.array([0.0, 0.5, 1.0]) * s, 5.0) for s in (0.5, 1.0)]
    agg = aggregate_curves(curves)
    fig = plots.plot_learning_curves(agg)
    mean_line = [line for line in fig.axes[0].get_lines() if line.get_label().startswith("mean of 2")]
    np.testing.assert_allclose(mean_line[0].get_ydata(), agg.mean)
    assert len(plots.plot_metric_curves({"td_loss": agg, "q_mean": agg}).axes) == 2
    fig = plots.plot_overview(tables, datasets, 10, probe=probe, curve=agg)
    assert len(fig.axes) == 4 and all(ax.axison for ax in fig.axes)
    fig = plots.plot_overview(tables, datasets, 10)
    assert [ax.axison for ax in fig.axes] == [True, True, False, False]
