"""The notebook's figures; every plot_* function returns a matplotlib Figure (save it with `save_figure`).

The draw_* helpers draw one panel on a given Axes; `plot_overview` puts four of them on one figure (the
notebook's notebooks/figures/demo_analysis.png).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from cqnas_lerobot.analysis.critic_probe import CriticProbe
from cqnas_lerobot.analysis.curves import AggregateCurve
from cqnas_lerobot.analysis.episodes import episode_slices
from cqnas_lerobot.analysis.signals import power_spectrum
from cqnas_lerobot.data.loader import OfflineData

LABELS = {
    "length": "length [steps]",
    "success": "success",
    "return": "return",
    "discounted_return": "discounted return",
    "jerk": "jerk ‖Δ²a‖",
    "hf_energy": "high-freq. energy share",
    "noise_std": "noise std estimate",
    "td_loss": "TD loss",
    "q_mean": "mean Q of the batch",
    "loss": "total loss",
    "margin_loss": "margin loss",
    "disagree_fraction": "greedy ≠ demo (coarse bin)",
    "decided_disagree_fraction": "greedy prefers another coarse bin",
    "tied_fraction": "tied coarse bins",
}
SUCCESS_COLORS = {True: "tab:green", False: "tab:red"}
EPISODE_METRICS = ("length", "return", "jerk", "hf_energy", "noise_std")


def save_figure(fig, fig_dir: str | Path | None, name: str, dpi: int = 100) -> Path | None:
    """Write fig as <fig_dir>/<name>.png when fig_dir is set; returns the path."""
    if not fig_dir:
        return None
    path = Path(fig_dir) / f"{name}.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def _episode_pos(data: OfflineData, episode: int) -> int:
    pos = np.flatnonzero(data.episode_index == episode)
    if len(pos) == 0:
        raise ValueError(
            f"episode {episode} is not loaded from {data.repo_id}; loaded: {data.episode_index.tolist()[:20]}"
        )
    return int(pos[0])


# ------------------------------------------------------------------------------------------------ panels
def draw_preset_box(ax, tables: dict[str, pd.DataFrame], metric: str, seed: int = 0) -> None:
    """Box of the episodes' `metric` per dataset, every episode a dot (green successful, red failed)."""
    names = list(tables)
    data = [tables[n][metric].astype(float).to_numpy() for n in names]
    ax.boxplot(data, showfliers=False, widths=0.6)
    rng = np.random.default_rng(seed)
    for i, (n, d) in enumerate(zip(names, data)):
        colors = [SUCCESS_COLORS[bool(s)] for s in tables[n]["success"]]
        ax.scatter(i + 1 + rng.uniform(-0.15, 0.15, len(d)), d, s=10, c=colors, alpha=0.8, zorder=3)
    ax.set_xticks(np.arange(1, len(names) + 1), names, rotation=30, ha="right")
    ax.set_title(LABELS.get(metric, metric), fontsize=10)
    ax.grid(axis="y", alpha=0.3)


def draw_action_trace(ax, datasets: dict[str, OfflineData], episode: int, dim: int) -> None:
    """Action dim `dim` over time of episode `episode` in each dataset that holds it."""
    for name, data in datasets.items():
        pos = np.flatnonzero(data.episode_index == episode)
        if len(pos):
            ax.plot(data.actions[episode_slices(data)[int(pos[0])], dim], lw=1.0, label=name)
    ax.grid(alpha=0.3)


def shade_disagreement(ax, probe: CriticProbe) -> None:
    """Red: the critic prefers another coarse bin for a_t than the demo's; grey: its coarse bins are tied
    there (the greedy bin is drawn at random)."""
    for tt in range(len(probe.q_demo)):
        if probe.disagrees_decided[tt]:
            ax.axvspan(tt - 0.5, tt + 0.5, color="tab:red", alpha=0.15, lw=0)
        elif probe.tied[tt]:
            ax.axvspan(tt - 0.5, tt + 0.5, color="grey", alpha=0.15, lw=0)


def probe_caption(probe: CriticProbe) -> str:
    return (
        f"red: greedy prefers another coarse bin ({probe.disagrees_decided.mean():.0%} of steps), "
        f"grey: tied bins ({probe.tied.mean():.0%})"
    )


def draw_probe_q(ax, probe: CriticProbe) -> None:
    """Q at k=0 of the demonstrated and of the greedy action, the return-to-go, and the steps where the
    greedy action takes another coarse bin (shaded, see `shade_disagreement`)."""
    t = np.arange(len(probe.q_demo))
    shade_disagreement(ax, probe)
    ax.plot(t, probe.q_demo[:, 0], label="Q(demo a_t)")
    ax.plot(t, probe.q_greedy[:, 0], label="Q(greedy a_t)")
    ax.plot(t, probe.mc_return, "k--", lw=1, label=f"return-to-go (γ={probe.gamma})")
    ax.set_xlim(-0.5, len(t) - 0.5)
    ax.set_ylabel("E[Q], k=0")
    ax.grid(alpha=0.3)


def draw_band(ax, curve: AggregateCurve, color: str = "tab:blue", label: str = "", ci: float = 0.95) -> None:
    """Mean across runs, its bootstrap band, each run as a thin line, the offline/online boundary."""
    for row in curve.values:
        ok = ~np.isnan(row)
        ax.plot(curve.x[ok], row[ok], lw=0.7, alpha=0.45, color=color, marker=".", ms=3)
    ax.fill_between(curve.x, curve.lo, curve.hi, color=color, alpha=0.2, lw=0, label=f"{ci:.0%} bootstrap CI")
    ax.plot(curve.x, curve.mean, color=color, lw=2.0, label=label or f"mean of {len(curve.values)} runs")
    ax.axvline(curve.offline_end, color="grey", ls="--", lw=1)
    ax.grid(alpha=0.3)


# ----------------------------------------------------------------------------------------------- figures
def plot_episodes(tables: dict[str, pd.DataFrame], metrics=EPISODE_METRICS):
    """Per-episode bars, one column per dataset, one row per metric; bar colour: success (green) or not."""
    fig, axes = plt.subplots(
        len(metrics),
        len(tables),
        figsize=(3.6 * len(tables), 1.7 * len(metrics)),
        squeeze=False,
        sharey="row",
    )
    for j, (name, t) in enumerate(tables.items()):
        colors = [SUCCESS_COLORS[bool(s)] for s in t["success"]]
        for i, m in enumerate(metrics):
            ax = axes[i, j]
            ax.bar(np.arange(len(t)), t[m].astype(float), color=colors, width=0.8)
            ax.grid(axis="y", alpha=0.3)
            if j == 0:
                ax.set_ylabel(LABELS.get(m, m), fontsize=9)
            if i == 0:
                ax.set_title(f"{name} ({t['success'].mean():.0%} success)")
            ax.set_xticks(np.arange(len(t)), t["episode"], fontsize=7)
        axes[-1, j].set_xlabel("episode")
    fig.suptitle("per episode (green: successful demo, red: failed)", y=1.0)
    fig.tight_layout()
    return fig


def plot_presets(tables: dict[str, pd.DataFrame], metrics=EPISODE_METRICS):
    """Datasets side by side: per metric a box of the episodes with every episode as a dot, and the
    success rate as bars."""
    names = list(tables)
    fig, axes = plt.subplots(1, len(metrics) + 1, figsize=(2.6 * (len(metrics) + 1), 3.2))
    for ax, m in zip(axes, metrics):
        draw_preset_box(ax, tables, m)
    ax = axes[-1]
    ax.bar(np.arange(len(names)), [tables[n]["success"].mean() for n in names], color="tab:blue")
    ax.set_xticks(np.arange(len(names)), names, rotation=30, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_title("success rate", fontsize=10)
    fig.suptitle("datasets side by side (dots: episodes; green successful, red failed)", y=1.02)
    fig.tight_layout()
    return fig


def plot_spectra(datasets: dict[str, OfflineData], cutoff: float = 0.25, motion_dims: int = 3):
    """Per dataset the mean over episodes of the power spectrum of the motion dims, each episode's spectrum
    divided by its mean over frequencies (1 = the level of white noise of the same energy), with the cutoff
    of `high_frequency_energy`."""
    fig, ax = plt.subplots(figsize=(7, 3.2))
    grid = np.linspace(0.02, 1, 50)
    for name, data in datasets.items():
        curves = []
        for sl in episode_slices(data):
            freq, power = power_spectrum(data.actions[sl], motion_dims)
            p = power.sum(1)[1:]  # the mean was removed: nothing at frequency 0
            if len(p) > 1 and p.sum() > 0:
                curves.append(np.interp(grid, freq[1:], p / p.mean()))
        if curves:
            ax.semilogy(grid, np.mean(curves, 0), label=name)
    ax.axvline(cutoff, color="grey", ls="--", lw=1)
    ax.axhline(1.0, color="grey", ls=":", lw=1)
    ax.set_xlabel("frequency / Nyquist")
    ax.set_ylabel("power / mean power")
    ax.set_title(
        f"action spectrum of the motion dims, mean over episodes (dashed: cutoff {cutoff:g})", fontsize=10
    )
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_frame_strip(data: OfflineData, episode: int, n_frames: int = 8):
    """n_frames evenly spaced frames of one episode, one row per camera."""
    if not data.images:
        raise ValueError(f"dataset {data.repo_id} has no camera loaded: load one with camera_keys")
    pos = _episode_pos(data, episode)
    sl = episode_slices(data)[pos]
    length = sl.stop - sl.start
    t = np.linspace(0, length - 1, min(n_frames, length)).round().astype(int)
    cams = list(data.images)
    fig, axes = plt.subplots(len(cams), len(t), figsize=(1.6 * len(t), 1.8 * len(cams)), squeeze=False)
    for i, cam in enumerate(cams):
        for j, tt in enumerate(t):
            ax = axes[i, j]
            ax.imshow(data.images[cam][sl.start + tt].transpose(1, 2, 0))
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"t={tt}", fontsize=9)
            if j == 0:
                ax.set_ylabel(cam.removeprefix("observation.images."), fontsize=9)
    fig.suptitle(f"{data.repo_id} episode {episode} (success: {bool(data.episode_success[pos])})", y=1.0)
    fig.tight_layout()
    return fig


def plot_action_traces(datasets: dict[str, OfflineData], episode: int, dim_names=("dx", "dy", "dz", "grip")):
    """Actions over time of the same episode index in each dataset, one row per action dim. The generated
    presets share env seeds per episode index, so the clean trace is the expert the noisy ones deviate from."""
    action_dim = next(iter(datasets.values())).actions.shape[1]
    names = list(dim_names)[:action_dim] + [f"a{i}" for i in range(len(dim_names), action_dim)]
    fig, axes = plt.subplots(action_dim, 1, figsize=(9, 1.6 * action_dim), sharex=True, squeeze=False)
    for d in range(action_dim):
        draw_action_trace(axes[d, 0], datasets, episode, d)
        axes[d, 0].set_ylabel(names[d])
    axes[0, 0].legend(loc="upper right", fontsize=8, ncol=len(datasets))
    axes[-1, 0].set_xlabel("step t")
    fig.suptitle(f"action traces, episode {episode}", y=1.0)
    fig.tight_layout()
    return fig


def plot_critic_probe(probe: CriticProbe, title: str = ""):
    """Top: expected Q of the demonstrated sequence per step k (heat map over t; blank past the episode end).
    Middle: Q at k=0 of the demonstrated and of the greedy action, and the discounted return-to-go.
    Bottom: |greedy - demo| at k=0; shaded where the greedy action takes another coarse bin (red) or the
    critic's coarse bins are tied (grey)."""
    t = np.arange(len(probe.q_demo))
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True, gridspec_kw={"height_ratios": [1.2, 1, 0.8]})
    im = axes[0].imshow(
        probe.q_demo.T,
        aspect="auto",
        origin="lower",
        cmap="viridis",
        interpolation="nearest",
        extent=(-0.5, len(t) - 0.5, -0.5, probe.q_demo.shape[1] - 0.5),
    )
    fig.colorbar(
        im, ax=axes, pad=0.01, fraction=0.04, label="E[Q]", location="right", shrink=0.3, anchor=(0, 1)
    )
    axes[0].set_ylabel("sequence step k")
    axes[0].set_title(f"{title}expected Q of the demonstrated action sequence a_t..a_(t+k)")
    draw_probe_q(axes[1], probe)
    axes[1].legend(fontsize=8, loc="upper left")
    axes[2].plot(t, probe.action_gap[:, 0], color="tab:purple", lw=1)
    shade_disagreement(axes[2], probe)
    axes[2].set_xlim(-0.5, len(t) - 0.5)
    axes[2].set_ylabel("|greedy − demo|")
    axes[2].set_xlabel("step t of the demonstration")
    axes[2].set_title(f"greedy a_t vs demonstrated; {probe_caption(probe)}", fontsize=9)
    axes[2].grid(alpha=0.3)
    return fig


def plot_probe_vs_noise(
    joined: dict[str, pd.DataFrame], x: str = "noise_std", y: str = "decided_disagree_fraction"
):
    """Per episode (dots, one colour per dataset): the greedy/demo disagreement against the noise estimate.
    `joined`: name -> episode_table merged with probe_table on 'episode'."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for name, t in joined.items():
        ax.scatter(t[x], t[y], s=18, label=name, alpha=0.8)
    ax.set_xlabel(LABELS.get(x, x))
    ax.set_ylabel(LABELS.get(y, y))
    ax.set_title("where the critic's greedy action leaves the demo", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_learning_curves(curve: AggregateCurve, ci: float = 0.95, metric: str = "success rate"):
    """Mean across runs with the bootstrap band, each run as a thin line, the offline/online boundary."""
    fig, ax = plt.subplots(figsize=(7.5, 4))
    draw_band(ax, curve, ci=ci)
    ax.text(curve.offline_end, 1.0, " online →", va="top", fontsize=8, color="grey")
    ax.set_xlabel("offline updates, then online environment steps")
    ax.set_ylabel(f"evaluation {metric}")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=8, loc="center right")
    ax.set_title(f"cqnas-train evaluation across {len(curve.values)} seeds (thin: each run)")
    fig.tight_layout()
    return fig


def plot_metric_curves(curves: dict[str, AggregateCurve], ci: float = 0.95):
    """Training metrics (metrics.jsonl) against the update count, one panel per metric, bands across runs."""
    fig, axes = plt.subplots(1, len(curves), figsize=(4.2 * len(curves), 3.2), squeeze=False)
    for ax, (key, curve) in zip(axes[0], curves.items()):
        draw_band(ax, curve, ci=ci)
        ax.set_title(LABELS.get(key, key), fontsize=10)
        ax.set_xlabel("update")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("training metrics across seeds (dashed: end of the offline phase)", y=1.02)
    fig.tight_layout()
    return fig


def plot_overview(
    tables: dict[str, pd.DataFrame],
    datasets: dict[str, OfflineData],
    episode: int,
    probe: CriticProbe | None = None,
    curve: AggregateCurve | None = None,
    metric: str = "noise_std",
):
    """One figure of the whole notebook: the noise estimate per dataset, the dx action of one episode in
    each dataset, the critic along a demonstration, and the learning curves across seeds."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    draw_preset_box(axes[0, 0], tables, metric)
    axes[0, 0].set_title(f"{LABELS.get(metric, metric)} per episode", fontsize=10)
    draw_action_trace(axes[0, 1], datasets, episode, 0)
    axes[0, 1].set_title(f"action dx, episode {episode}", fontsize=10)
    axes[0, 1].set_xlabel("step t")
    axes[0, 1].legend(fontsize=8)
    if probe is not None:
        draw_probe_q(axes[1, 0], probe)
        axes[1, 0].set_title(f"critic along demo episode {probe.episode}\n{probe_caption(probe)}", fontsize=9)
        axes[1, 0].set_xlabel("step t")
        axes[1, 0].legend(fontsize=8, loc="upper left")
    else:
        axes[1, 0].set_axis_off()
    if curve is not None:
        draw_band(axes[1, 1], curve)
        axes[1, 1].set_ylim(-0.05, 1.05)
        axes[1, 1].set_title(f"evaluation success across {len(curve.values)} seeds", fontsize=10)
        axes[1, 1].set_xlabel("offline updates, then online env steps")
        axes[1, 1].legend(fontsize=8, loc="upper left")
    else:
        axes[1, 1].set_axis_off()
    fig.tight_layout()
    return fig


def plot_campaign_records(runs: pd.DataFrame, curves: pd.DataFrame):
    """The campaign's records (analysis.campaign_records), one column per (task, noise): evaluation success
    along the online phase per method (thin: each seed, thick: the mean; an offline-only method is its
    dashed level), and each run's final success against the share of its own online episodes it solved."""
    cells = list(runs.groupby(["task", "noise"], sort=True).groups)
    fig, axes = plt.subplots(2, len(cells), figsize=(5 * len(cells), 7), squeeze=False)
    colors = {label: f"C{i}" for i, label in enumerate(sorted(runs["label"].unique()))}
    for col, (task, noise) in enumerate(cells):
        top, bottom = axes[0, col], axes[1, col]
        cell_runs = runs[(runs.task == task) & (runs.noise == noise)]
        cell_curves = curves[(curves.task == task) & (curves.noise == noise)]
        for label, group in cell_runs.groupby("label"):
            c, n = colors[label], len(group)
            seeds = cell_curves[cell_curves.label == label]
            if seeds.empty:
                top.axhline(
                    group.final_success.mean(), color=c, ls="--", label=f"{label} ({n}, offline only)"
                )
                continue
            for _, seed in seeds.groupby("seed"):
                top.plot(seed.env_step, seed.success, color=c, alpha=0.25, lw=0.8)
            mean = seeds.groupby("env_step").success.mean()
            top.plot(mean.index, mean.values, color=c, lw=2, label=f"{label} ({n} seeds)")
            bottom.scatter(group.online_solved, group.final_success, color=c, label=label)
        top.set(
            title=f"{task}, {noise}",
            xlabel="online env steps",
            ylabel="evaluation success",
            ylim=(-0.05, 1.05),
        )
        bottom.set(
            xlabel="share of its own online episodes solved",
            ylabel="final success",
            xlim=(-0.05, 1.05),
            ylim=(-0.05, 1.05),
        )
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig
