"""Our update against a recording of the authors' TensorFlow graph, number by number.

The recording (``../shared/testdata/authors_update_pp_n2.npz``, described in its
``AUTHORS_UPDATE.md``) holds the initial variables of the authors' IS learner on predator-prey
N = 2, two batches, every forward tensor and gradient of one update at those weights, the
weights after 1 and 5 updates of a race-free execution of their graph (``seq_*``), and their
acting function. :func:`parity_table` loads the variables into the ``authors`` preset's learner
through one name map (:func:`variable_map`), runs our code on the batches and returns the
largest absolute difference per recorded tensor.

Not compared, with the reason: ``target/attention*`` (their target attention is never copied
from the online one, never updated and feeds only ``alpha_targ``, which no loss uses; it is
loaded so that ``alpha_targ`` can be compared at the initial weights, but our polyak step moves
it), and ``step*/`` (their single-``sess.run`` update is racy and differs from one process to
the next, see the recording's notes; only the race-free ``seq_*`` is a reference).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from .config import preset
from .maddpg import MADDPG, all_agents, td_target, to_members
from .schemes.base import SchemeContext

#: the recording, a copy of ``../shared/testdata/authors_update_pp_n2.npz`` kept with the tests
DEFAULT_RECORDING = Path(__file__).resolve().parents[1] / "tests" / "data" / "authors" / "authors_update_pp_n2.npz"

N_AGENTS, OBS_DIM, ACT_DIM = 2, 22, 2
#: the authors' max_est_time: predicted states per rollout (msg_idx + 1)
ROLLOUT_STATES = 6


def load_recording(path: str | Path = DEFAULT_RECORDING) -> tuple[dict[str, np.ndarray], dict]:
    """The recording's arrays and its ``meta``."""
    d = np.load(path)
    arrays = {k: d[k] for k in d.files if k != "meta"}
    return arrays, json.loads(str(d["meta"]))


def authors_learner() -> MADDPG:
    """The ``authors`` preset's learner for predator-prey N = 2, one seed, in float32."""
    cfg = preset("authors", env="PP-N2-v0", scheme="is", seeds=(0,)).resolve()
    ctx = SchemeContext(seeds=(0,), n_agents=N_AGENTS, obs_dim=OBS_DIM, action_dim=ACT_DIM, config=cfg)
    return MADDPG(ctx)


def _layers(prefix: str, layers) -> dict[str, Any]:
    out = {}
    for k, layer in enumerate(layers):
        name = "dense" if k == 0 else f"dense_{k}"
        out[f"{prefix}/{name}/kernel"] = layer.weight
        out[f"{prefix}/{name}/bias"] = layer.bias
    return out


def variable_map(learner: MADDPG) -> dict[str, tuple[torch.Tensor, int]]:
    """TF variable name (``main/0pi/dense/kernel``, ...) -> (our stacked parameter, agent index).

    The authors' kernels are ``[in, out]`` like ours (``y = x K + b``); their bias ``[out]`` is
    our ``bias[s, i, 0]``. The layers map one to one:

    ====================================  ============================================================
    theirs (agent ``i``)                  ours (slice ``[seed 0, agent i]``)
    ====================================  ============================================================
    ``<i>pi/dense, dense_1, dense_2``     ``agents.actor.layers[0..2]``
    ``<i>q/dense`` (own branch)           ``critics.own``
    ``<i>q/dense_1`` (others branch)      ``critics.others``
    ``<i>q/dense_2, dense_3``             ``critics.merge.layers[0..1]``
    ``<i>om/dense_{3h}..dense_{3h+2}``    ``scheme.itgm.action_predictor.heads[h].layers[0..2]``
    ``<i>model/dense..dense_3``           ``scheme.itgm.observation_predictor.layers[0..3]``
    ``attention<i>/W_a, V_a, M_a``        ``scheme.w_k``, ``scheme.w_v``, ``scheme.w_q``
    ====================================  ============================================================
    """
    out: dict[str, tuple[torch.Tensor, int]] = {}
    for scope, agents, critics in (("main", learner.agents, learner.critics), ("target", learner.target_agents, learner.target_critics)):
        scheme = agents.scheme
        for i in range(N_AGENTS):
            named = {}
            named.update(_layers(f"{scope}/{i}pi", agents.actor.layers))
            named.update(_layers(f"{scope}/{i}q", [critics.own, critics.others, *critics.merge.layers]))
            heads = [layer for head in scheme.itgm.action_predictor.heads for layer in head.layers]
            named.update(_layers(f"{scope}/{i}om", heads))
            named.update(_layers(f"{scope}/{i}model", scheme.itgm.observation_predictor.layers))
            named.update({f"{scope}/attention{i}/W_a": scheme.w_k.weight, f"{scope}/attention{i}/V_a": scheme.w_v.weight,
                          f"{scope}/attention{i}/M_a": scheme.w_q.weight})
            out.update({k: (v, i) for k, v in named.items()})
    return out


def member_slice(tensor: torch.Tensor, agent: int) -> torch.Tensor:
    """Our parameter (or gradient) of (seed 0, ``agent``) in the authors' layout."""
    t = tensor[0, agent]
    return t[0] if t.dim() == 2 and t.shape[0] == 1 and tensor.shape[-2] == 1 else t


def load_variables(learner: MADDPG, arrays: dict[str, np.ndarray], prefix: str = "init") -> None:
    """Copy the recorded variables ``prefix/<var>`` into ``learner`` (main and target)."""
    vmap = variable_map(learner)
    with torch.no_grad():
        for name, (param, i) in vmap.items():
            value = torch.as_tensor(arrays[f"{prefix}/{name}"], dtype=param.dtype)
            param[0, i].copy_(value.reshape(param[0, i].shape))


def recorded_batch(arrays: dict[str, np.ndarray], which: str = "batch") -> dict[str, torch.Tensor]:
    """A recorded batch as our replay rows ``[S=1, B, N, F]`` (see :mod:`is_core.replay`).

    ``act_prev`` is not recorded (the ``authors`` preset recomputes ``m^{t-1}`` with ``a^t``); it is
    left at zeros. ``msg_prev`` is the received message where the recording has it (``batch2``)."""
    f = lambda key: torch.as_tensor(np.stack([arrays[f"{which}/{key}_{i}"] for i in range(N_AGENTS)], axis=1), dtype=torch.float32)
    obs, act = f("obs1"), f("acts")
    b = obs.shape[0]
    rows = {
        "obs_prev": f("obs3"), "act_prev": torch.zeros_like(act), "msg_pp": f("msg"), "first": torch.zeros(b, 1),
        "obs": obs, "act": act, "msg_prev": f("msg_in") if f"{which}/msg_in_0" in arrays else torch.zeros_like(f("msg")),
        "reward": f("rews"), "next_obs": f("obs2"), "done": torch.as_tensor(arrays[f"{which}/done_0"], dtype=torch.float32).unsqueeze(-1),
    }
    return {k: v.unsqueeze(0) for k, v in rows.items()}


def _per_agent(x: torch.Tensor) -> list[np.ndarray]:
    """``[1, N, B, ...]`` -> one ``[B, ...]`` array per agent."""
    return [x[0, i].detach().double().numpy() for i in range(x.shape[1])]


def _rollout_tensors(learner: MADDPG, obs, act, received) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Actions ``[S,N,B,T,A]`` (step 0 and the imagined p_1..p_{T-1}), imagined states ``[S,N,B,T,O]``
    (o_hat_1..o_hat_T) and the first predicted delta, as the authors' ``pi_trj``, ``model_trj``, ``model``."""
    itgm = learner.scheme.itgm
    traj = itgm.rollout(obs, act, received, learner.agents.policy, horizon=ROLLOUT_STATES + 1)
    actions = traj[..., :ROLLOUT_STATES, OBS_DIM:]
    states = traj[..., 1:, :OBS_DIM]
    return actions, states, states[..., 0, :] - obs


def forward_tensors(learner: MADDPG, rows: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """Our values of the recording's ``fwd/<name>_<i>`` tensors (keys without the prefix)."""
    b = to_members(rows)
    policy, scheme = learner.agents.policy, learner.scheme
    heads = scheme.itgm.action_predictor.heads
    out: dict[str, np.ndarray] = {}

    def put(name: str, x: torch.Tensor) -> None:
        for i, v in enumerate(_per_agent(x)):
            out[f"{name}_{i}"] = v

    m_tilde, extras = learner.recompute_messages(b)
    put("m_ph__", m_tilde)
    put("alpha", extras["attention"])
    obs3, act, mu = b["obs_prev"], b["act"], b["msg_pp"]
    put("pi_x3", policy(obs3, mu))
    actions, states, delta = _rollout_tensors(learner, obs3, act, mu)
    put("pi_trj_x3", actions)
    put("model_trj_x3", states)
    put("model_x3", delta)
    for h, head in enumerate(heads):
        for i, (v3, v) in enumerate(zip(_per_agent(head(obs3)), _per_agent(head(b["obs"])))):
            out[f"om_x3_{i}_{h}"], out[f"om_{i}_{h}"] = v3, v
    own = policy(b["obs"], m_tilde)
    put("pi", own)
    put("q", learner.critics(b["obs"], all_agents(b["act"])))
    put("q_pi", learner.critics(b["obs"], all_agents(own)))
    next_act = learner.target_agents.policy(b["next_obs"], m_tilde)
    put("pi_targ", next_act)
    next_q = learner.target_critics(b["next_obs"], all_agents(next_act))
    put("q_pi_targ", next_q)
    put("backup", td_target(b["reward"], b["done"], next_q, learner.cfg.gamma))
    _, states2, delta2 = _rollout_tensors(learner, b["obs"], b["act"], m_tilde)
    put("model", delta2)
    put("model_trj", states2)
    msg_x, extras_x = learner.agents.send(b["obs"], b["act"], m_tilde, training=True)
    put("msg_x", msg_x)
    put("alpha_x", extras_x["attention"])
    _, extras_t = learner.target_agents.send(b["next_obs"], b["act"], m_tilde, training=True)
    put("alpha_targ", extras_t["attention"])
    losses = learner.losses(b)
    for ours, theirs in (("critic_loss", "q_loss"), ("actor_loss", "pi_loss"), ("action_predictor_loss", "om_loss")):
        for i in range(N_AGENTS):
            out[f"{theirs}_{i}"] = np.asarray(float(losses[ours][0, i].detach()))
    # the authors' model_loss is the vector mse * (1 - done_b); our loss is its sum (predictor_loss_reduction="sum")
    per_sample = losses["observation_predictor_loss"].detach()[..., None] / (1.0 - b["done"][..., 0]).sum(-1, keepdim=True) * (1.0 - b["done"][..., 0])
    put("model_loss", per_sample)
    for i in range(N_AGENTS):
        out[f"model_loss_sum_{i}"] = np.asarray(float(losses["observation_predictor_loss"][0, i].detach()))
    return out


#: the authors' optimiser names, by the network they train (``<i>pi``, ``<i>q``, ``<i>model``, ``<i>om``)
OPTIMIZERS = ("pi", "q", "model", "om")


def gradients(learner: MADDPG, rows: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    """Our gradients in the recording's ``grad/<opt>/<var>`` layout (keys without the prefix),
    as the ``authors`` preset's update computes them at the current weights."""
    _, message_grads = learner.per_agent_gradients(to_members(rows))
    vmap = variable_map(learner)
    message_params = learner.scheme.actor_parameters()
    res: dict[str, np.ndarray] = {}
    for name, (param, i) in vmap.items():
        if not name.startswith("main/"):
            continue
        net = name.split("/")[1]
        if net.startswith("attention"):
            k = next(j for j, p in enumerate(message_params) if p is param)
            agent = int(net[len("attention"):])
            for l in range(N_AGENTS):  # every receiver's optimiser updates every attention module
                res[f"pi{l}/{name}"] = member_slice(message_grads[l][k], agent).double().numpy()
            continue
        opt = next(o for o in OPTIMIZERS if net[1:] == o)
        res[f"{opt}{i}/{name}"] = member_slice(param.grad, i).double().numpy()
    return res


def weights(learner: MADDPG) -> dict[str, np.ndarray]:
    """Every mapped variable's current value, in the authors' layout."""
    return {name: member_slice(param.detach(), i).double().numpy() for name, (param, i) in variable_map(learner).items()}


def acting(learner: MADDPG, obs: np.ndarray, received: np.ndarray) -> dict[str, np.ndarray]:
    """The authors' ``get_action_message_model_trj(obs, 0, msg)`` for ``obs[T, N, O]``, ``received[T, N, d_m]``
    (each row one acting call): actions, emitted messages, first predicted delta and imagined states."""
    with torch.no_grad():
        o = torch.as_tensor(obs, dtype=torch.float32).transpose(0, 1).unsqueeze(0)        # [1, N, T, O]
        m = torch.as_tensor(received, dtype=torch.float32).transpose(0, 1).unsqueeze(0)
        a = learner.agents.policy(o, m).clamp(-1.0, 1.0)
        msg, _ = learner.agents.send(o, a, m, training=False)
        _, states, delta = _rollout_tensors(learner, o, a, m)
    back = lambda x: x[0].transpose(0, 1).double().numpy()  # [N, T, ...] -> [T, N, ...]
    return {"a": back(a), "msg": back(msg), "model": back(delta), "model_trj": back(states)}


#: every recorded tensor of one update (forward values, gradients, the acting function) agrees within TOL
TOL = 1e-5
#: after 1 and 5 Adam steps (the ``seq_*`` groups) every element agrees within SEQ_TOL and at most
#: SEQ_SHARE of a group's elements lie beyond TOL. Adam divides each gradient element by its own
#: running scale, so an element whose gradient nearly cancels over the batch moves by a sizeable
#: part of a learning-rate step whatever its size, and the float32 rounding of that sum (which
#: differs between CPUs' kernels) shows up in it: measured on one AMD EPYC, 1 element of 128 of
#: agent 1's critic bias after 5 steps on batch2 (its first moment changes sign over the steps)
#: differs by 2.2e-5 while the other 127 agree within 2e-8; on an earlier machine all were within
#: 1.5e-7. Dropping any of the four checked details moves whole tensors by more than 1e-4.
SEQ_TOL = 1e-4
SEQ_SHARE = 1e-3


def _errors(ours: np.ndarray, theirs: np.ndarray) -> np.ndarray:
    theirs = np.asarray(theirs, dtype=np.float64)
    if ours.shape != theirs.shape and ours.size == theirs.size and ours.shape[-1:] == (1,):
        ours = ours.reshape(theirs.shape)  # our [B, 1] value heads against their [B]
    if ours.shape != theirs.shape:
        raise ValueError(f"shape {ours.shape} differs from the recording's {theirs.shape}")
    return np.abs(ours - theirs).ravel()


def _max_err(ours: np.ndarray, theirs: np.ndarray) -> float:
    e = _errors(ours, theirs)
    return float(e.max()) if e.size else 0.0


def group_within_tolerance(rows: list[dict[str, Any]]) -> tuple[bool, str]:
    """Whether the rows of one group of :func:`parity_errors` meet the tolerance (``TOL``; for the
    ``seq_*`` groups ``SEQ_TOL`` with at most ``SEQ_SHARE`` of the elements beyond ``TOL``), and why not."""
    if not rows:
        return False, "no tensors"
    group = rows[0]["group"]
    if not group.startswith("seq_") or group.startswith("seq_losses"):
        bad = {r["name"]: r["max_abs_err"] for r in rows if not r["max_abs_err"] <= TOL}
        return not bad, f"{group}: beyond {TOL:g}: {bad}"
    bad = {r["name"]: r["max_abs_err"] for r in rows if not r["max_abs_err"] <= SEQ_TOL}
    over, size = sum(r["n_over_tol"] for r in rows), sum(r["size"] for r in rows)
    ok = not bad and over <= SEQ_SHARE * size
    return ok, f"{group}: beyond {SEQ_TOL:g}: {bad}; {over} of {size} elements beyond {TOL:g}"


def parity_errors(path: str | Path = DEFAULT_RECORDING) -> list[dict[str, Any]]:
    """One row per recorded tensor: ``{"group", "name", "max_abs_err", "max_abs_value"}``.

    Groups: ``fwd``/``fwd2`` (forward tensors on ``batch``/``batch2``), ``grad``/``grad2``,
    ``seq_step1``, ``seq_step5``, ``seq_b2step1``, ``seq_b2step5`` (every variable after 1 and 5
    updates, main and target, less the unused target attention), and ``act`` (acting function)."""
    torch.set_grad_enabled(True)
    arrays, _ = load_recording(path)
    rows: list[dict[str, Any]] = []

    def add(group: str, name: str, ours: np.ndarray, theirs: np.ndarray) -> None:
        e = _errors(np.asarray(ours), theirs)
        rows.append({"group": group, "name": name, "max_abs_err": float(e.max()) if e.size else 0.0,
                     "n_over_tol": int((e > TOL).sum()), "size": int(e.size),
                     "max_abs_value": float(np.max(np.abs(theirs))) if np.size(theirs) else 0.0})

    for which, fwd, grad, seq in (("batch", "fwd", "grad", "seq_"), ("batch2", "fwd2", "grad2", "seq_b2")):
        learner = authors_learner()
        load_variables(learner, arrays)
        batch = recorded_batch(arrays, which)
        ours = forward_tensors(learner, batch)
        for name, v in ours.items():
            if name.startswith("model_loss_sum_"):
                i = name.rsplit("_", 1)[1]
                add(fwd, name, v, np.asarray(arrays[f"{fwd}/model_loss_{i}"], dtype=np.float64).sum())
            else:
                add(fwd, name, v, arrays[f"{fwd}/{name}"])
        for name, v in gradients(learner, batch).items():
            add(grad, name, v, arrays[f"{grad}/{name}"])
        missing = sorted({k.split("/", 1)[1] for k in arrays if k.startswith(f"{fwd}/")} - set(ours))
        if missing:
            raise ValueError(f"{fwd}: recorded tensors without a counterpart here: {missing}")
        learner = authors_learner()
        load_variables(learner, arrays)
        losses = {"q_loss": [], "pi_loss": [], "om_loss": [], "q": [], "model_loss": []}
        members = to_members(batch)
        for k in range(1, 6):
            with torch.no_grad():
                losses["q"].append(learner.critics(members["obs"], all_agents(members["act"]))[0, ..., 0])
            out = learner.update(batch)
            # the losses of each update, at the weights before it (the recording's seq_losses)
            losses["q_loss"].append(out["critic_loss"][0])
            losses["pi_loss"].append(out["actor_loss"][0])
            losses["om_loss"].append(out["action_predictor_loss"][0])
            losses["model_loss"].append((out["observation_predictor_loss"][0] / batch["obs"].shape[1]).unsqueeze(-1).expand(-1, batch["obs"].shape[1]))
            if k in (1, 5):
                group = f"{seq}step{k}"
                for name, v in weights(learner).items():
                    if not name.startswith("target/attention"):
                        add(group, name, v, arrays[f"{group}/{name}"])
        group = "seq_losses" if which == "batch" else "seq_losses2"
        for name, vals in losses.items():
            add(group, name, torch.stack(vals).double().numpy(), arrays[f"{group}/{name}"])
    learner = authors_learner()
    load_variables(learner, arrays)
    for case, received in (("zero", np.zeros_like(arrays["act/msg_in_run"])), ("run", arrays["act/msg_in_run"])):
        ours = acting(learner, arrays["act/obs"], received)
        for k, v in ours.items():
            add("act", f"{k}_{case}", v, arrays[f"act/{k}_{case}"])
    return rows


def parity_table(path: str | Path = DEFAULT_RECORDING):
    """:func:`parity_errors` summarised per group (a pandas DataFrame): tensors compared, the
    largest error, which tensor has it, and the largest recorded magnitude."""
    df = pd.DataFrame(parity_errors(path))
    worst = df.loc[df.groupby("group", sort=False)["max_abs_err"].idxmax()]
    summary = df.groupby("group", sort=False).agg(tensors=("name", "size"), elements=("size", "sum"),
                                                   elements_over_1e_5=("n_over_tol", "sum"), max_abs_value=("max_abs_value", "max"))
    summary["max_abs_err"] = worst.set_index("group")["max_abs_err"]
    summary["worst_tensor"] = worst.set_index("group")["name"]
    return summary.reset_index()


# ----------------------------------------------------------------------------- learning curves
#: the authors' learning curves on PP N=2 (copies of ../shared/anchors, with their README)
ANCHORS_DIR = Path(__file__).resolve().parents[1] / "book" / "results" / "authors_anchors"
#: the window of the side-by-side comparison: evaluations with WINDOW[0] < step <= WINDOW[1]
WINDOW = (60_000, 90_000)
#: our metrics.csv column -> the anchors' column, for the three compared quantities
CURVE_COLUMNS = {"eval_return": "test_return_mean", "train_return": "ep_return_train_mean", "q_mean": "q_mean"}


def load_anchors(directory: str | Path = ANCHORS_DIR) -> pd.DataFrame:
    """The authors' curves in our metrics layout: ``source`` ("authors"), ``seed``, ``step`` and the
    columns of :data:`CURVE_COLUMNS` (``eval_return`` = their deterministic test return, ``q_mean`` =
    their logged ``QVals``, the mean ``Q_i(o, a)`` of the epoch's updates)."""
    import pandas as pd

    frames = []
    for path in sorted(Path(directory).glob("authors_is_pp_n2_seed*.csv")):
        d = pd.read_csv(path)
        frames.append(pd.DataFrame({"source": "authors", "seed": int(path.stem.rsplit("seed", 1)[1]), "step": d["env_steps"],
                                    **{ours: d[theirs] for ours, theirs in CURVE_COLUMNS.items()}}))
    return pd.concat(frames, ignore_index=True)


def window_summary(curves: pd.DataFrame, window: tuple[int, int] = WINDOW) -> pd.DataFrame:
    """Per ``source`` and ``seed``: the mean of each compared quantity over the evaluations in
    ``window`` (``lo < step <= hi``), and how many evaluations that is."""
    lo, hi = window
    w = curves[(curves["step"] > lo) & (curves["step"] <= hi)]
    out = w.groupby(["source", "seed"])[list(CURVE_COLUMNS)].mean()
    out["evaluations"] = w.groupby(["source", "seed"]).size()
    return out.reset_index()


def plot_against_authors(curves: pd.DataFrame, references: dict[str, float] | None = None, window: tuple[int, int] = WINDOW):
    """Test return, training return and mean Q over environment steps, one line per (source, seed),
    sources coloured alike; the comparison window shaded, ``references`` (e.g. random actions) as
    dashed lines on the return panels. Returns the figure."""
    import matplotlib.pyplot as plt

    titles = {"eval_return": "test return (no noise)", "train_return": "training return (with noise)", "q_mean": "mean Q(o, a) of the updates"}
    sources = list(dict.fromkeys(curves["source"]))
    colours = dict(zip(sources, ["black", "tab:red", "tab:blue", "tab:green", "tab:purple"]))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, col in zip(axes, CURVE_COLUMNS):
        for (source, seed), g in curves.groupby(["source", "seed"], sort=False):
            g = g.sort_values("step")
            ax.plot(g["step"] / 1000, g[col], color=colours[source], alpha=0.8, lw=1.2,
                    label=f"{source}" if seed == curves[curves["source"] == source]["seed"].min() else None)
        if col != "q_mean":
            for k, (name, value) in enumerate((references or {}).items()):
                ax.axhline(value, ls="--", lw=1, color="grey", alpha=0.8)
                ax.annotate(name, (0.01, value), xycoords=("axes fraction", "data"), fontsize=8, color="grey", va="bottom")
        ax.axvspan(window[0] / 1000, window[1] / 1000, color="0.92", zorder=0)
        ax.set_title(titles[col])
        ax.set_xlabel("environment steps (thousands)")
    axes[0].set_ylabel("return per episode (per-agent mean)")
    axes[0].legend(loc="upper left", fontsize=9)
    fig.tight_layout()
    return fig


#: the recipes drawn beside the authors' curve, with their legend names (recipe "" is the paper preset)
OUR_RECIPES = {"authors": "ours, authors preset", "": "ours, paper preset", "paper_r1": "ours, round-1 reading"}


def our_curves(results: str | Path, env: str = "PP-N2-v0", scheme: str = "is", recipes: dict[str, str] = OUR_RECIPES,
               complete_only: bool = False) -> pd.DataFrame:
    """Our stored runs of ``scheme`` on ``env`` in the layout of :func:`load_anchors`, one ``source`` per
    recipe of ``recipes`` (the longest run of each recipe; an unfinished run is drawn as far as it got
    unless ``complete_only``)."""
    from .experiments import resolve_results
    from .runs import load_all_metrics

    df = load_all_metrics(resolve_results(results), complete_only=complete_only)
    df = df[(df["env"] == env) & (df["scheme"] == scheme) & (df["horizon"] == 5) & df["recipe"].isin(list(recipes))]
    frames = []
    for recipe, g in df.groupby("recipe", sort=False):
        run = g.loc[g["total_steps"].idxmax(), "run"]
        g = g[g["run"] == run]
        frames.append(g.assign(source=recipes[recipe])[["source", "seed", "step", *CURVE_COLUMNS]])
    order = {name: k for k, name in enumerate(recipes.values())}
    out = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["source", "seed", "step", *CURVE_COLUMNS])
    return out.sort_values(["source", "seed", "step"], key=lambda c: c.map(order) if c.name == "source" else c, ignore_index=True)


#: MADDPG beside them, with the paper preset: the baseline the paper measures IS against, at the same budget
MADDPG_RECIPES = {"": "ours, MADDPG, paper preset"}


def curves_beside_authors(results: str | Path, env: str = "PP-N2-v0") -> pd.DataFrame:
    """The authors' curves (:func:`load_anchors`), our IS runs of each recipe of :data:`OUR_RECIPES`
    and our MADDPG runs of :data:`MADDPG_RECIPES`, in one frame (one ``source`` each)."""
    return pd.concat([load_anchors(), our_curves(results, env), our_curves(results, env, "maddpg", MADDPG_RECIPES)],
                     ignore_index=True)


#: the bar of the parity issue over WINDOW: mean training return and mean Q of our seeds at least these
BAR = {"train_return": 5.0, "q_mean": 10.0}


def bar_check(summary: pd.DataFrame, source: str, reference: str = "authors") -> pd.DataFrame:
    """The bar over the window for one of our sources: mean training return >= 5.0, mean Q >= 10
    (means over its seeds), and test returns that overlap the authors' (the range of our seeds'
    window means meets the range of theirs). One row per criterion with ours, the bar and a verdict."""
    ours, theirs = summary[summary["source"] == source], summary[summary["source"] == reference]
    rows = []
    for col, bar in BAR.items():
        value = float(ours[col].mean()) if len(ours) else float("nan")
        rows.append({"criterion": f"mean {col} >= {bar}", "ours": f"{value:.2f} (seeds: {', '.join(f'{v:.2f}' for v in ours[col])})",
                     "authors": f"{', '.join(f'{v:.2f}' for v in theirs[col])}", "met": bool(value >= bar)})
    lo, hi = ours["eval_return"].min(), ours["eval_return"].max()
    tlo, thi = theirs["eval_return"].min(), theirs["eval_return"].max()
    rows.append({"criterion": "test return overlaps the authors' (range of seed means)", "ours": f"{lo:.2f} to {hi:.2f}",
                 "authors": f"{tlo:.2f} to {thi:.2f}", "met": bool(len(ours) and hi >= tlo and lo <= thi)})
    return pd.DataFrame(rows)
