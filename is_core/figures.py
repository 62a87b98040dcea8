"""Figures and tables of the paper, drawn from run files and recorded episodes (matplotlib)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from matplotlib.ticker import FuncFormatter, MaxNLocator

from .config import ATTENTION_DIM, MESSAGE_DIM, PRESETS, TrainConfig
from .experiments import SCHEME_COLORS

AGENT_COLORS = ["tab:red", "tab:green", "tab:blue", "tab:orange", "tab:purple"]


def setting_title(env: str, panel: str | None = None) -> str:
    """A panel title a reader knows from the paper: ``"PP-N3-PO-v0"`` -> ``"PP, N = 3, partially
    observable"``, with the paper's panel letter in front when given (``"(b) PP, N = 3"``); an
    environment id of another form is returned as it is."""
    from .envs import parse_id

    parts = parse_id(env)
    if not parts:
        return env
    title = f"{parts[0]}, N = {parts[1]}" + (", partially observable" if parts[2] else "")
    return f"({panel}) {title}" if panel else title


def step_label(x: float, _pos=None) -> str:
    """An environment-step tick as the figures print it: ``0``, ``500``, ``50k``, ``1.5M``."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if abs(x) >= 1e3 else f"{x:g}"


def plot_learning_curves(curves: pd.DataFrame, envs: Sequence[str], labels: Sequence[str] | None = None,
                         references: dict[str, dict[str, float]] | None = None, titles: dict[str, str] | None = None,
                         ncols: int = 3, value_name: str = "evaluation return", panels: dict[str, str] | None = None):
    """One panel per environment: mean over seeds with its 95% band, per scheme label.

    ``curves`` comes from :func:`is_core.experiments.learning_curves`; ``references`` maps an
    environment to reference returns (``{"random": x, "heuristic": y}``) drawn as dashed lines.
    The y-range follows the curves and the random line; a reference far outside it (the scripted
    heuristic of a task not learned yet) is written in the panel instead of squashing the curves.
    One legend below the panels lists every label of every panel. A panel's title is
    ``titles[env]`` where given, else :func:`setting_title` with the paper's panel letter from
    ``panels`` (e.g. :data:`is_core.report.FIG3_PANELS`).
    """
    import matplotlib.pyplot as plt

    envs = list(envs)
    ncols = min(ncols, len(envs))
    nrows = -(-len(envs) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.8 * ncols, 3.6 * nrows), squeeze=False)
    if labels is None:  # the paper's order (MADDPG, DIAL, TarMAC, Comm-OA, ATOC, IS), then the others as they come
        seen = list(dict.fromkeys(curves["label"]))
        paper = list(SCHEME_COLORS)
        labels = sorted(seen, key=lambda lab: (paper.index(lab) if lab in paper else len(paper), seen.index(lab)))
    labels = list(labels)
    legend: dict[str, object] = {}
    for k, env in enumerate(envs):
        ax = axes[k // ncols][k % ncols]
        sub = curves[curves["env"] == env]
        lo_hi = []
        for label in labels:
            c = sub[sub["label"] == label].sort_values("step")
            if c.empty:
                continue
            color = SCHEME_COLORS.get(label)
            (line,) = ax.plot(c["step"], c["mean"], color=color, lw=1.6)
            legend.setdefault(label, line)
            lo_hi += [c["mean"].min(), c["mean"].max()]
            if c["low"].notna().any():
                ax.fill_between(c["step"], c["low"], c["high"], color=color, alpha=0.15, lw=0)
                lo_hi += [c["low"].min(), c["high"].max()]
        refs = (references or {}).get(env, {})
        if "random" in refs:
            lo_hi.append(refs["random"])
        if sub.empty:
            ax.text(0.5, 0.5, "no stored run", transform=ax.transAxes, ha="center", va="center", color="gray")
        lo, hi = (min(lo_hi), max(lo_hi)) if lo_hi else (0.0, 1.0)
        span = max(hi - lo, 1e-6)
        off_scale = []
        for name, val in refs.items():
            if lo_hi and not (lo - span <= val <= hi + span):
                off_scale.append(f"{name}: {val:.1f}")
                continue
            line = ax.axhline(val, ls="--", lw=0.9, color="gray" if name == "random" else "silver")
            legend.setdefault(name, line)
        if off_scale:
            ax.text(0.02, 0.97, "off the scale: " + ", ".join(off_scale), transform=ax.transAxes, ha="left", va="top",
                    fontsize=8, color="dimgray")
        ax.set_title((titles or {}).get(env) or setting_title(env, (panels or {}).get(env)))
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))  # few ticks, in thousands: 200,000 reads "200k"
        ax.xaxis.set_major_formatter(FuncFormatter(step_label))
        ax.set_ylabel(value_name)
        ax.grid(alpha=0.3)
    for k in range(len(envs), nrows * ncols):
        axes[k // ncols][k % ncols].axis("off")
    fig.tight_layout()
    names = list(legend)
    fig.legend([legend[n] for n in names], names, loc="upper center", ncol=min(len(names), 6), frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    return fig


#: the diagnostics :func:`plot_diagnostics` draws, with their axis labels
DIAGNOSTICS = {"eval_return": "evaluation return", "action_saturation": "share of |a| > 0.99 (evaluation)",
               "q_mean": "mean Q(o, a) of the updates"}


def plot_diagnostics(df: pd.DataFrame, by: str = "run", columns: dict[str, str] = DIAGNOSTICS):
    """Return, action saturation and mean Q over environment steps, one line per ``by`` group
    (default: per run folder), the mean over its seeds with the seeds' range shaded. ``df`` has
    the columns of ``metrics.csv`` (e.g. :func:`is_core.experiments.load_results`); runs stored
    before a column existed are left out of that panel. Returns the figure."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(columns), figsize=(5 * len(columns), 3.8), squeeze=False)
    handles = {}
    for ax, (col, title) in zip(axes[0], columns.items()):
        if col in df.columns:
            for k, (name, g) in enumerate(df.groupby(by, sort=False)):
                per_step = g.groupby("step")[col]
                mean = per_step.mean()
                if mean.isna().all():
                    continue
                (line,) = ax.plot(mean.index, mean.values, lw=1.4, color=f"C{k % 10}")
                ax.fill_between(mean.index, per_step.min().values, per_step.max().values, color=f"C{k % 10}", alpha=0.15, lw=0)
                handles.setdefault(name, line)
        ax.set_title(title)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    if handles:
        fig.legend(list(handles.values()), list(handles), loc="upper center", ncol=min(len(handles), 3), frameon=False,
                   bbox_to_anchor=(0.5, 0.0), fontsize=8)
    return fig


def pp_positions(obs_vector: np.ndarray, n_agents: int) -> tuple[np.ndarray, np.ndarray]:
    """Predators ``[N, 2]`` and prey ``[9, 2]`` of one PP observation (removed prey read (0, 0))."""
    predators = obs_vector[: 2 * n_agents].reshape(n_agents, 2)
    prey = obs_vector[2 * n_agents: 2 * n_agents + 18].reshape(9, 2)
    return predators, prey


def plot_imagined_trajectories(record: dict, n_agents: int, times: Sequence[int], seed_index: int = 0, episode: int = 0):
    """Fig. 5: row ``i`` shows agent ``i``'s imagined trajectory of *every* agent at the chosen times.

    ``record`` is ``evaluate(..., record=True)`` of an IS learner on PP: ``obs[T+1,S,E,N,O]``,
    ``trajectory[T,S,N,E,H,O+A]``, ``attention[T,S,N,E,H]``. Squares: prey; crosses: true positions
    at ``t``; circles: imagined positions at ``t+1..t+H-1``, their opacity proportional to the
    attention weight of that imagined step (the true step ``t`` is the cross; its weight is printed).
    """
    import matplotlib.pyplot as plt

    obs = np.asarray(record["obs"])[:, seed_index, episode]                  # [T+1, N, O]
    traj = np.asarray(record["trajectory"])[:, seed_index, :, episode]       # [T, N, H, O+A]
    att = np.asarray(record["attention"])[:, seed_index, :, episode]         # [T, N, H]
    h = traj.shape[2]
    fig, axes = plt.subplots(n_agents, len(times), figsize=(2.6 * len(times), 2.6 * n_agents), squeeze=False)
    for row in range(n_agents):
        for col, t in enumerate(times):
            ax = axes[row][col]
            predators, prey = pp_positions(obs[t, row], n_agents)
            alive = np.abs(prey).sum(-1) > 0
            ax.scatter(prey[alive, 0], prey[alive, 1], marker="s", c="black", s=30)
            w = att[t, row]
            for j in range(n_agents):
                ax.scatter(*predators[j], marker="x", c=AGENT_COLORS[j], s=60, zorder=3)
                future, _ = zip(*[pp_positions(traj[t, row, k], n_agents) for k in range(1, h)]) if h > 1 else ((), ())
                for k, pos in enumerate(future, start=1):
                    alpha = float(np.clip(w[k] / max(w.max(), 1e-9), 0.08, 1.0))
                    ax.scatter(*pos[j], marker="o", s=40, color=AGENT_COLORS[j], alpha=alpha, edgecolors="none")
            ax.set_xlim(-0.05, 1.05)
            ax.set_ylim(-0.05, 1.05)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"t={t}  " + " ".join(f"{x:.2f}" for x in w), fontsize=7)
            if col == 0:
                ax.set_ylabel(f"agent {row + 1}'s imagination", color=AGENT_COLORS[row])
    fig.tight_layout()
    return fig


def table2(envs: Sequence[str] = ("PP", "CN", "TJ"), schemes: Sequence[str] = ("maddpg", "tarmac", "dial", "atoc", "is"),
           cfg: TrainConfig | None = None) -> pd.DataFrame:
    """The paper's Table 2 rendered from the ``paper`` preset (never retyped)."""
    cfg = cfg or PRESETS["paper"]
    uses_message = {"maddpg": False}
    uses_attention = {"tarmac": True, "atoc": True, "is": True}
    rows = {
        "Replay buffer size": lambda s: f"{cfg.buffer_size:,}",
        "Discount factor": lambda s: cfg.gamma,
        "Mini-batch size": lambda s: cfg.batch_size,
        "Optimizer": lambda s: "Adam",
        "Learning rate (actor / critic)": lambda s: f"{cfg.actor_lr:g} / {cfg.critic_lr:g}",
        "Number of hidden layers (all networks)": lambda s: len(cfg.hidden),
        "Number of hidden units per layer": lambda s: cfg.hidden[0],
        "Activation function for hidden layer": lambda s: "ReLU",
    }
    table = {name: {s: fn(s) for s in schemes} for name, fn in rows.items()}
    for fam in envs:
        table[f"Message dimension on {fam}"] = {s: (MESSAGE_DIM[fam] if uses_message.get(s, True) else "-") for s in schemes}
    for fam in envs:
        table[f"Attention dimension on {fam}"] = {s: (ATTENTION_DIM[fam] if uses_attention.get(s, False) else "-") for s in schemes}
    table["Imagined trajectory length H"] = {s: (cfg.horizon if s == "is" else "-") for s in schemes}
    from .experiments import SCHEME_LABELS

    df = pd.DataFrame(table).T
    df.columns = [SCHEME_LABELS.get(s, s) for s in schemes]
    return df


def plot_message_ablation(summary: pd.DataFrame, env: str):
    """The message ablations on one setting: per run (``label``), the mean drop of the evaluation
    return under each ablation with its 95% interval over seeds (:func:`is_core.analysis.ablation_summary`).
    A bar above zero: the ablation costs return. Returns the figure."""
    import matplotlib.pyplot as plt

    s = summary[summary["env"] == env]
    labels, variants = list(dict.fromkeys(s["label"])), list(dict.fromkeys(s["variant"]))
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(labels) * len(variants) / 2), 3.8))
    width = 0.8 / max(len(variants), 1)
    for j, variant in enumerate(variants):
        v = s[s["variant"] == variant].set_index("label").reindex(labels)
        x = np.arange(len(labels)) + (j - (len(variants) - 1) / 2) * width
        err = np.vstack([v["drop"] - v["low"], v["high"] - v["drop"]])
        ax.bar(x, v["drop"], width, yerr=np.nan_to_num(err), capsize=2, label=variant, color=f"C{j}")
    ax.axhline(0, color="black", lw=0.8)
    ax.set_xticks(np.arange(len(labels)), labels, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("drop of the evaluation return")
    ax.set_title(f"Message ablations, {env}")
    ax.legend(fontsize=8, ncol=min(len(variants), 5), frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def _finish_axes(ax, xlabel: str, ylabel: str, legend_size: int) -> None:
    """The axis labels, a frameless legend and a light grid of the analysis figures."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=legend_size, frameon=False)
    ax.grid(alpha=0.3)


def plot_sensing_range(summary: pd.DataFrame, trained_ranges: dict[str, float] | None = None,
                       references: pd.DataFrame | None = None):
    """Return against the sensing range it was evaluated with (log scale), one line per task the policies
    were trained on (:func:`is_core.analysis.sensing_range_sweep`), with 95% intervals over seeds shaded;
    ``trained_ranges`` (task -> its own range) marks each task's training range, ``references`` (columns
    ``sensor_range, random, heuristic``: :func:`is_core.train.reference_returns` at each range) draws
    random actions and the scripted heuristic given the same range. Returns the figure."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    if references is not None:
        r = references.sort_values("sensor_range")
        ax.plot(r["sensor_range"], r["heuristic"], color="black", ls="--", lw=1, label="scripted heuristic, same range")
        ax.plot(r["sensor_range"], r["random"], color="gray", ls=":", lw=1, label="random actions")
    for j, (trained, g) in enumerate(summary.groupby("trained_on", sort=False)):
        g = g.sort_values("sensor_range")
        ax.plot(g["sensor_range"], g["mean"], marker="o", color=f"C{j}", label=f"trained on {trained}")
        ax.fill_between(g["sensor_range"], g["low"], g["high"], color=f"C{j}", alpha=0.2)
        if trained_ranges and trained in trained_ranges:
            ax.axvline(trained_ranges[trained], color=f"C{j}", ls=":", lw=1)
    ax.set_xscale("log")
    _finish_axes(ax, "sensing range at evaluation (entities nearer are seen; log scale)", "evaluation return", 8)
    fig.tight_layout()
    return fig


def plot_imagination_accuracy(summary: pd.DataFrame, weights: pd.DataFrame | None = None):
    """Imagined-trajectory error over the "stand still" error per imagined step ``k``, one line per
    ``run`` and quantity (:func:`is_core.analysis.accuracy_summary`), with 95% intervals; with
    ``weights`` (columns ``run, k, weight``) the mean attention weight per step in a second panel."""
    import matplotlib.pyplot as plt

    panels = 2 if weights is not None else 1
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 3.8), squeeze=False)
    ax = axes[0, 0]
    for j, ((run, quantity), g) in enumerate(summary.groupby(["run", "quantity"], sort=False)):
        ax.errorbar(g["k"], g["ratio"], yerr=np.nan_to_num(np.vstack([g["ratio"] - g["low"], g["high"] - g["ratio"]])),
                    marker="o", capsize=3, label=f"{run}: {quantity}", color=f"C{j}")
    ax.axhline(1.0, color="black", lw=0.8, ls="--")
    _finish_axes(ax, "imagined step k", "error / stand-still error", 7)
    if weights is not None:
        ax2 = axes[0, 1]
        for j, (run, g) in enumerate(weights.groupby("run", sort=False)):
            w = g.groupby("k")["weight"].mean()
            ax2.plot(w.index, w.values, marker="s", label=run, color=f"C{j}")
        _finish_axes(ax2, "imagined step k (0: the true step)", "mean attention weight", 7)
    fig.tight_layout()
    return fig


def plot_attention_over_time(df: pd.DataFrame, title: str = ""):
    """IS's attention weight per imagined step ``k`` (rows) and episode step ``t`` (columns),
    averaged over seeds (:func:`is_core.analysis.attention_over_time`). Returns the figure."""
    import matplotlib.pyplot as plt

    grid = df.groupby(["k", "t"])["weight"].mean().unstack("t")
    fig, ax = plt.subplots(figsize=(8, 2.6))
    im = ax.imshow(grid.to_numpy(), aspect="auto", cmap="viridis", origin="lower")
    ax.set_yticks(range(len(grid.index)), [f"k+{k}" if k else "k" for k in grid.index])
    ax.set_xlabel("episode step t")
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label="attention weight")
    fig.tight_layout()
    return fig
