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


def combine(rows: Sequence[dict]) -> dict:
    """All sub-checks together: reproduced only when every measured one is and none is missing."""
    verdicts = [r["verdict"] for r in rows]
    if any(v == "not yet measured" for v in verdicts):
        verdict = "not yet measured" if all(v == "not yet measured" for v in verdicts) else "partly measured: " + (
            "none reproduced" if "reproduced" not in verdicts else "some reproduced")
    else:
        verdict = "reproduced" if all(v == "reproduced" for v in verdicts) else (
            "not reproduced" if "reproduced" not in verdicts else "partly reproduced")
    return {"ours": "<br>".join(r["ours"] for r in rows), "verdict": verdict}


FIG3_ENVS = ("PP-N2-v0", "PP-N3-v0", "PP-N4-v0", "CN-N3-v0", "TJ-N3-v0", "TJ-N4-v0")


def reproduction_table(df: pd.DataFrame, attention: pd.DataFrame | None = None, last: int = 3) -> pd.DataFrame:
    """One row per claim: ``claim``, ``paper`` (where it is shown), ``ours``, ``verdict``."""
    envs = FIG3_ENVS
    rows = []

    def add(claim, paper, result):
        rows.append({"claim": claim, "paper": paper, **result})

    add("Comm-OA performs similarly to MADDPG", "Fig. 3 (a)-(f)",
        combine([{**similar(df, e, "Comm-OA", "MADDPG", last), "ours": f"{e}: " + similar(df, e, "Comm-OA", "MADDPG", last)["ours"]} for e in envs]))
    for scheme in ("DIAL", "TarMAC", "ATOC"):
        add(f"{scheme} outperforms MADDPG except on PP N=4", "Fig. 3",
            combine([{**beats(df, e, scheme, "MADDPG", last), "ours": f"{e}: " + beats(df, e, scheme, "MADDPG", last)["ours"]} for e in envs if e != "PP-N4-v0"]))
    for e in envs:
        add(f"IS outperforms every baseline on {e}", "Fig. 3",
            combine([beats(df, e, "IS", b, last) for b in BASELINES]))
    for e in ("PP-N4-v0", "TJ-N3-v0"):
        add(f"Every H (3, 5, 7) outperforms MADDPG at the end on {e}", "Fig. 4",
            combine([beats(df, e, lab, "MADDPG", last) for lab in ("IS (H=3)", "IS", "IS (H=7)")]))
        add(f"H = 7 trains slower than H = 3 and H = 5 on {e} (first half of the budget)", "Fig. 4",
            _slower(df, e, "IS (H=7)", ("IS (H=3)", "IS")))
        add(f"IS with attention beats IS without attention on {e}", "Fig. 4",
            beats(df, e, "IS", "IS (no attention)", last))
    for e in ("PP-N2-v0", "PP-N3-v0"):
        add(f"IS outperforms MADDPG-p on {e}", "Fig. 6", beats(df, e, "IS", "MADDPG-p", last))
    if attention is not None and not attention.empty:
        for name, top in (("Fully observable PP (N=3)", ("k", "k+4")), ("Partially observable PP (N=3)", ("k", "k+1"))):
            if name in attention.index:
                w = attention.loc[name]
                best = tuple(w.sort_values(ascending=False).index[:2])
                ok = set(best) == set(top)
                add(f"{name}: the largest attention weights are on {top[0]} and {top[1]}", "Table 1",
                    {"ours": " ".join(f"{c}={w[c]:.2f}" for c in w.index), "verdict": "reproduced" if ok else "not reproduced"})
            else:
                add(f"{name}: attention weights", "Table 1", {"ours": "no stored run", "verdict": "not yet measured"})
    return pd.DataFrame(rows)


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
