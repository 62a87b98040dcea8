"""The reproduction report: one row per claim of the paper's sections 5.2-5.3 and appendix C.

Each claim is checked on the stored runs: the final performance of a variant is, per seed,
the mean evaluation return over the last ``last`` evaluations; a comparison "A beats B" is
*reproduced* when the 95% Student-t interval of the per-seed difference of means (Welch) lies
above zero, *not reproduced* when it does not, and *not yet measured* when a run is missing.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from .experiments import _t975

BASELINES = ("MADDPG", "DIAL", "TarMAC", "Comm-OA", "ATOC")


def final_per_seed(df: pd.DataFrame, env: str, label: str, last: int = 3) -> np.ndarray | None:
    g = df[(df["env"] == env) & (df["label"] == label)]
    if g.empty:
        return None
    steps = sorted(g["step"].unique())[-last:]
    return g[g["step"].isin(steps)].groupby("seed")["eval_return"].mean().to_numpy()


def difference_ci(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Mean of ``a`` minus mean of ``b`` and its 95% Welch interval."""
    d = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2:
        return d, math.nan, math.nan
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = math.sqrt(va + vb)
    dof = (va + vb) ** 2 / max(va**2 / (len(a) - 1) + vb**2 / (len(b) - 1), 1e-300)
    half = _t975(max(1, int(round(dof)))) * se
    return d, d - half, d + half


def _fmt(x: np.ndarray) -> str:
    from .experiments import mean_ci95

    m, lo, hi = mean_ci95(list(x))
    return f"{m:.2f} [{lo:.2f}, {hi:.2f}]" if not math.isnan(lo) else f"{m:.2f}"


def beats(df: pd.DataFrame, env: str, a: str, b: str, last: int = 3) -> dict:
    """Does ``a`` beat ``b`` on ``env``? ``ours`` gives both means (95% intervals) and the difference."""
    xa, xb = final_per_seed(df, env, a, last), final_per_seed(df, env, b, last)
    if xa is None or xb is None:
        missing = [n for n, x in ((a, xa), (b, xb)) if x is None]
        return {"ours": f"no stored run of {', '.join(missing)}", "verdict": "not yet measured"}
    d, lo, hi = difference_ci(xa, xb)
    verdict = "reproduced" if lo > 0 else "not reproduced"
    steps = int(df[(df["env"] == env) & (df["label"] == a)]["step"].max())
    return {"ours": f"{a} {_fmt(xa)} vs {b} {_fmt(xb)}; difference {d:.2f} [{lo:.2f}, {hi:.2f}] ({len(xa)}/{len(xb)} seeds, {steps:,} steps)",
            "verdict": verdict}


def similar(df: pd.DataFrame, env: str, a: str, b: str, last: int = 3) -> dict:
    """``a`` performs like ``b``: the 95% interval of the difference contains zero."""
    out = beats(df, env, a, b, last)
    if out["verdict"] == "not yet measured":
        return out
    xa, xb = final_per_seed(df, env, a, last), final_per_seed(df, env, b, last)
    _, lo, hi = difference_ci(xa, xb)
    out["verdict"] = "reproduced" if (lo <= 0 <= hi) else "not reproduced"
    return out


def _missing_names(ours: str) -> list[str]:
    """The tasks or variants an unmeasured check lacks: ``"PP-N3-v0: no stored run of A, B"`` ->
    ``["PP-N3-v0"]``; ``"no stored run of A, B"`` or ``"no stored run for: A, B"`` -> ``["A", "B"]``."""
    if ": no stored run" in ours and not ours.startswith("no stored run"):
        return [ours.split(": no stored run")[0]]
    rest = ours.replace("no stored run for: ", "").replace("no stored run of ", "").replace("no stored run", "")
    return [x.strip() for x in rest.split(",") if x.strip()]


def combine(rows: Sequence[dict]) -> dict:
    """All sub-checks together: reproduced only when every measured one is and none is missing."""
    verdicts = [r["verdict"] for r in rows]
    if any(v == "not yet measured" for v in verdicts):
        verdict = "not yet measured" if all(v == "not yet measured" for v in verdicts) else "partly measured: " + (
            "none reproduced" if "reproduced" not in verdicts else "some reproduced")
    else:
        verdict = "reproduced" if all(v == "reproduced" for v in verdicts) else (
            "not reproduced" if "reproduced" not in verdicts else "partly reproduced")
    measured = [r["ours"] for r in rows if r["verdict"] != "not yet measured"]
    missing = [r["ours"] for r in rows if r["verdict"] == "not yet measured"]
    if missing:
        # one line for what is missing: the tasks (or variants) without their runs
        where = [w for m in missing for w in _missing_names(m)]
        measured.append("no stored run for: " + ", ".join(dict.fromkeys(where)))
    return {"ours": "<br>".join(measured), "verdict": verdict}


FIG3_ENVS = ("PP-N2-v0", "PP-N3-v0", "PP-N4-v0", "CN-N3-v0", "TJ-N3-v0", "TJ-N4-v0")
#: A claim judged by looking at a figure, not by a statistic.
QUALITATIVE = "qualitative: judged on the figure's page"


def _per_env(check, df, envs, a, b, last):
    return combine([{**r, "ours": f"{e}: " + r["ours"]} for e in envs for r in [check(df, e, a, b, last)]])


def reproduction_table(df: pd.DataFrame, attention: pd.DataFrame | None = None, last: int = 3) -> pd.DataFrame:
    """One row per claim of the book's reproduction page, numbered as there:
    ``#``, ``claim``, ``paper`` (where it is shown), ``ours``, ``verdict``."""
    envs = FIG3_ENVS
    not_n4 = tuple(e for e in envs if e != "PP-N4-v0")
    rows = []

    def add(claim, paper, result):
        rows.append({"#": len(rows) + 1, "claim": claim, "paper": paper, **result})

    add("Comm-OA performs like MADDPG on every task", "Fig. 3 (a)-(f)", _per_env(similar, df, envs, "Comm-OA", "MADDPG", last))
    for scheme in ("DIAL", "TarMAC", "ATOC"):
        add(f"{scheme} outperforms MADDPG on every task except PP N=4", "Fig. 3 (a), (b), (d)-(f)",
            _per_env(beats, df, not_n4, scheme, "MADDPG", last))
    add("On PP N=4, DIAL, TarMAC and ATOC gain nothing over MADDPG", "Fig. 3 (c)",
        combine([{**r, "ours": f"{a}: " + r["ours"]} for a in ("DIAL", "TarMAC", "ATOC")
                 for r in [similar(df, "PP-N4-v0", a, "MADDPG", last)]]))
    for e in envs:
        add(f"IS outperforms every other scheme on {e}", "Fig. 3", combine([beats(df, e, "IS", b, last) for b in BASELINES]))
    add("The imagined trajectories are plans that change when messages arrive", "Fig. 5",
        {"ours": "see the imagined trajectories on the Fig. 5 page", "verdict": QUALITATIVE})
    add("The attention weight is highest at the imagined step where the agent reaches a prey", "Fig. 5",
        {"ours": "see the attention weights on the Fig. 5 page", "verdict": QUALITATIVE})
    fig4 = ("PP-N4-v0", "TJ-N3-v0")
    add("H = 7 trains more slowly than H = 3 and H = 5 (first half of the budget)", "Fig. 4 (a), (b)",
        combine([{**r, "ours": f"{e}: " + r["ours"]} for e in fig4 for r in [_slower(df, e, "IS (H=7)", ("IS (H=3)", "IS"))]]))
    add("IS with any H in {3, 5, 7} ends above MADDPG", "Fig. 4 (a), (b)",
        combine([{**r, "ours": f"{e}: " + r["ours"]} for e in fig4 for lab in ("IS (H=3)", "IS", "IS (H=7)")
                 for r in [beats(df, e, lab, "MADDPG", last)]]))
    add("IS with attention outperforms IS with averaged steps", "Fig. 4 (a), (b)",
        _per_env(beats, df, fig4, "IS", "IS (no attention)", last))
    add("On PP N=4, IS without attention trains faster than MADDPG but ends at a similar return", "Fig. 4 (a)",
        combine([_slower(df, "PP-N4-v0", "MADDPG", ("IS (no attention)",)), similar(df, "PP-N4-v0", "IS (no attention)", "MADDPG", last)]))
    add("On TJ N=3, IS without attention improves training speed and final return over MADDPG", "Fig. 4 (b)",
        combine([_slower(df, "TJ-N3-v0", "MADDPG", ("IS (no attention)",)), beats(df, "TJ-N3-v0", "IS (no attention)", "MADDPG", last)]))
    for name, top in (("Fully observable PP (N=3)", ("k", "k+4")), ("Partially observable PP (N=3)", ("k", "k+1"))):
        claim = f"{name}: the largest average attention weights are on steps {top[0]} and {top[1]}"
        if attention is not None and name in attention.index:
            add(claim, "Table 1", largest_weights(attention.loc[name], top))
        else:
            add(claim, "Table 1", {"ours": "no stored run", "verdict": "not yet measured"})
    for e in ("PP-N2-v0", "PP-N3-v0"):
        add(f"IS outperforms MADDPG-p on {e}", "Fig. 6", beats(df, e, "IS", "MADDPG-p", last))
    return pd.DataFrame(rows)


#: How much the two largest average attention weights must exceed every other one before they
#: count as "the largest" (with H = 5 a uniform attention gives 0.2 everywhere).
WEIGHT_MARGIN = 0.01


def largest_weights(w: pd.Series, top: Sequence[str], margin: float = WEIGHT_MARGIN) -> dict:
    """Table 1's claims: are the steps ``top`` the largest average weights, each ahead of every
    other step by at least ``margin``? Near-uniform weights (all within ``margin`` of each
    other) do not reproduce the claim, whatever order rounding gives them."""
    ours = " ".join(f"{c}={w[c]:.3f}" for c in w.index)
    others = [c for c in w.index if c not in top]
    ahead = min(w[c] for c in top) - max(w[c] for c in others)
    if w.max() - w.min() < margin:
        return {"ours": ours + f" (uniform to within {margin})", "verdict": "not reproduced"}
    return {"ours": ours, "verdict": "reproduced" if ahead >= margin else "not reproduced"}


def _slower(df: pd.DataFrame, env: str, slow: str, fast: Sequence[str]) -> dict:
    """Mean evaluation return over the first half of the evaluations: lower for ``slow`` than each of ``fast``."""
    def early(label):
        g = df[(df["env"] == env) & (df["label"] == label)]
        if g.empty:
            return None
        steps = sorted(g["step"].unique())
        return g[g["step"].isin(steps[: max(1, len(steps) // 2)])].groupby("seed")["eval_return"].mean().to_numpy()

    xs = early(slow)
    parts = []
    for f in fast:
        xf = early(f)
        if xs is None or xf is None:
            parts.append({"ours": f"no stored run of {slow if xs is None else f}", "verdict": "not yet measured"})
            continue
        d, lo, hi = difference_ci(xf, xs)
        parts.append({"ours": f"{f} minus {slow} over the first half: {d:.2f} [{lo:.2f}, {hi:.2f}]",
                      "verdict": "reproduced" if lo > 0 else "not reproduced"})
    return combine(parts)
