"""The numbers the book's prose quotes are the stored runs' numbers.

The chapters (book/*.md) are written by hand, so a re-trained or added run could leave a sentence
quoting an old mean or interval. Each page below lists the quantities its prose quotes; each is
recomputed from the stored runs of the ``short`` recipe (``is_core.report``: final performance
over the last three evaluations, 95% intervals, one decimal, a difference at the steps both
schemes reached) and must appear on that page
verbatim. When a run changes, this test names the page and the number to update.
"""
from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from is_core import report
from is_core.experiments import TABLE1_STEPS, load_results, mean_ci95

BOOK = Path(__file__).resolve().parents[1] / "book"
SIX = ("MADDPG", "DIAL", "TarMAC", "Comm-OA", "ATOC", "IS")
#: the schemes of the PP N=4 panel (the prose quotes each), and those stored there at 100,000 steps
#: (the prose quotes them at 100,000 and at 50,000 steps)
PP_N4 = SIX
PP_N4_100K = SIX
#: and those stored at 200,000 steps too (quoted at 200,000, 100,000 and 50,000 steps)
PP_N4_200K = ("MADDPG", "IS")
#: and those stored at 300,000 steps too, continued from their 200,000-step runs' checkpoints (quoted at 300,000 steps
#: as well; a quantity quoted at 200,000 steps is read from their first 200,000 steps, the 200,000-step runs' own)
PP_N4_300K = ("MADDPG", "IS")
#: and those trained from the start to 300,000 steps (short-300k), whose first 100,000 steps repeat the stored
#: 100,000-step runs bit for bit: quoted at 300,000 and 200,000 steps too, and at 100,000 where the page reads the six
PP_N4_300K_FROM_START = ("DIAL", "TarMAC", "Comm-OA")
#: every scheme stored past 100,000 steps on PP N=4
PP_N4_PAST_100K = tuple(lab for lab in SIX if lab in PP_N4_300K + PP_N4_300K_FROM_START)


#: the PP N=4 quantities at 200,000 and 300,000 steps of the schemes trained there from the start
PP_N4_FROM_START_QUOTES = ([("final@", "PP-N4-v0", lab, s) for lab in PP_N4_300K_FROM_START for s in (200_000, 300_000)]
                           + [("diff@", "PP-N4-v0", a, b, s) for lab in PP_N4_300K_FROM_START for s in (200_000, 300_000)
                              for a, b in ((lab, "MADDPG"), ("IS", lab))])
#: PP N=4's IS: the stored 100,000-step run, and the 200,000-step run merged from two seed shards that replaced it
#: (its first 100,000 steps a replicate of the stored run; the pages quote both)
PP_N4_IS_100K = "PP-N4-v0__is-H5__100000steps__seeds0-1-2-3-4__short"
PP_N4_IS_200K = "PP-N4-v0__is-H5__200000steps__seeds0-1-2-3-4__short"
PP_N4_IS_300K = "PP-N4-v0__is-H5__300000steps__seeds0-1-2-3-4__short"
#: and PP N=4's MADDPG: the stored 100,000-step run (continued from the 50,000-step one) and the 200,000-step run,
#: its five seeds stacked, trained from the start, that replaced both (a replicate; the pages quote the stored runs too)
PP_N4_MADDPG_50K = "PP-N4-v0__maddpg__50000steps__seeds0-1-2-3-4__short"
PP_N4_MADDPG_100K = "PP-N4-v0__maddpg__100000steps__seeds0-1-2-3-4__short"
PP_N4_MADDPG_200K = "PP-N4-v0__maddpg__200000steps__seeds0-1-2-3-4__short"
PP_N4_MADDPG_300K = "PP-N4-v0__maddpg__300000steps__seeds0-1-2-3-4__short"
#: the IS runs Table 1, Fig. 5 and the imagination analysis read on Table 1's two tasks: the longest budget both are
#: stored at (is_core.experiments.TABLE1_STEPS)
TABLE1_IS = {env: f"{env}__is-H5__{TABLE1_STEPS}steps__seeds0-1-2-3-4__short" for env in ("PP-N3-v0", "PP-N3-PO-v0")}
#: the schemes stored at 100,000 steps on PP N=2 (quoted at 100,000 and at 50,000 steps)
PP_N2_100K = SIX
#: and those stored at 200,000 steps too (quoted at 200,000 steps as well; their first 100,000 steps repeat the
#: stored 100,000-step runs bit for bit)
PP_N2_200K = ("MADDPG", "DIAL", "TarMAC", "Comm-OA", "ATOC", "IS")
#: the schemes' labels in the book -> their run folders' scheme part
FOLDER_SCHEME = {"MADDPG": "maddpg", "DIAL": "dial", "TarMAC": "tarmac", "Comm-OA": "comm_oa", "ATOC": "atoc",
                 "IS": "is-H5", "MADDPG-p": "maddpg_p-H5"}
#: and on PP N=3 (all six too: quoted at 200,000 steps, their first 100,000 and 50,000 steps repeating the stored runs)
PP_N3_200K = ("MADDPG", "DIAL", "TarMAC", "Comm-OA", "ATOC", "IS")
#: per setting, the schemes stored at 200,000 steps where the others stopped at 100,000
AT_200K = {"PP-N2-v0": PP_N2_200K, "PP-N3-v0": PP_N3_200K}
#: and Fig. 6's MADDPG-p, stored at 200,000 steps on PP N=2 and N=3 (trained from the start; its first 100,000 steps
#: repeat the stored 100,000-step run bit for bit)
FIG6_200K = {"PP-N2-v0": ("MADDPG-p",), "PP-N3-v0": ("MADDPG-p",)}


def runs_200k(env: str) -> dict[str, str]:
    """Label -> the 200,000-step run folder of each scheme :data:`AT_200K` stores at 200,000 steps on ``env``."""
    return {lab: f"{env}__{FOLDER_SCHEME[lab]}__200000steps__seeds0-1-2-3-4__short" for lab in AT_200K[env]}


PP_N2_RUNS_200K = runs_200k("PP-N2-v0")
PP_N2_MADDPG_200K = PP_N2_RUNS_200K["MADDPG"]
#: PP N=2's longest run per scheme, its 300,000-step one (all six of AT_300K): the weights book/results keeps, which
#: the analyses of the beyond-the-paper page replay
PP_N2_LONGEST = {lab: f"PP-N2-v0__{FOLDER_SCHEME[lab]}__300000steps__seeds0-1-2-3-4__short" for lab in SIX}


#: per setting, the schemes stored past 100,000 steps whose plain "final" and "diff" quotes on the pages were written
#: at 100,000 steps, before their longer runs were stored: PP N=2's and PP N=3's 200,000-step runs (Fig. 3's and
#: Fig. 6's), and PP N=4's runs trained from the start to 300,000 steps (PP N=4's MADDPG and IS, continued to 300,000
#: steps, are quoted at 300,000 as plain quantities and at shorter budgets explicitly)
READ_AT_100K = {env: AT_200K[env] + FIG6_200K.get(env, ()) for env in AT_200K} | {"PP-N4-v0": PP_N4_300K_FROM_START}


def at_budget(quantities: list[tuple], longer: dict[str, tuple], steps: int) -> list[tuple]:
    """A page's quantities read at ``steps``: a final performance of a scheme that ``longer`` lists for its setting
    (stored past ``steps`` there), or a difference with such a scheme on either side, becomes the same quantity from
    the evaluations up to ``steps``; the longer budgets' quantities are listed on their own."""
    return [(q[0] + "@", *q[1:], steps) if q[0] in ("final", "diff") and q[1] in longer
            and any(lab in longer[q[1]] for lab in q[2:]) else q for q in quantities]


def at_100k(quantities: list[tuple]) -> list[tuple]:
    """A page's quantities written at 100,000 steps (the budget every scheme of the setting reached) for the schemes
    of :data:`READ_AT_100K`."""
    return at_budget(quantities, READ_AT_100K, 100_000)


#: per setting, the schemes stored at 300,000 steps on PP N=2 and PP N=3 (`short-300k`: PP N=2's MADDPG trained from the
#: start, the others continued from their 200,000-step runs), whose plain "final" and "diff" quotes on the pages were
#: written at 200,000 steps
AT_300K: dict[str, tuple] = {"PP-N2-v0": SIX, "PP-N3-v0": ()}
#: and Fig. 6's MADDPG-p, stored at 300,000 steps on PP N=2 (trained from the start, its kernels set to AVX2 as the
#: 200,000-step run's were, whose every logged number its first 200,000 steps repeat)
FIG6_300K = {"PP-N2-v0": ("MADDPG-p",)}
#: the schemes whose plain quotes written at 200,000 steps are read there
READ_AT_200K = {env: AT_300K[env] + FIG6_300K.get(env, ()) for env in AT_300K}


def at_200k(quantities: list[tuple]) -> list[tuple]:
    """A page's quantities written at 200,000 steps, read there for the schemes of :data:`READ_AT_200K`."""
    return at_budget(quantities, READ_AT_200K, 200_000)


def upto(df, steps: int):
    """Each seed's longest run (:func:`report.one_run_per_seed`), its evaluations up to ``steps``: the runs as a page
    written at ``steps`` read them once longer runs landed."""
    d = report.one_run_per_seed(df)
    return d[d["step"] <= steps]


def before_pp_n2_at_300k(df):
    """Each seed's longest run, PP N=2's cut at 200,000 steps: the runs as the aggregate view read them before PP N=2's
    300,000-step runs landed (the aggregate bullet's history)."""
    d = report.one_run_per_seed(df)
    return d[(d["env"] != "PP-N2-v0") | (d["step"] <= 200_000)]


def test_at_budget_reads_only_the_longer_schemes_plain_quotes_at_the_budget():
    q = [("final", "E", "A"), ("final", "E", "B"), ("diff", "E", "B", "A"), ("diff", "F", "A", "B"), ("early", "E", "A", "B"),
         ("final@", "E", "A", 50_000)]
    assert at_budget(q, {"E": ("A",)}, 200_000) == [
        ("final@", "E", "A", 200_000), ("final", "E", "B"), ("diff@", "E", "B", "A", 200_000), ("diff", "F", "A", "B"),
        ("early", "E", "A", "B"), ("final@", "E", "A", 50_000)]


def diffs_200k(env: str) -> list[tuple]:
    """The differences a setting's 200,000-step bullet quotes: each scheme stored there minus MADDPG, IS minus each."""
    labels = AT_200K[env]
    return ([("diff", env, a, "MADDPG") for a in labels if a != "MADDPG"]
            + [("diff", env, "IS", b) for b in labels if b not in ("IS", "MADDPG") and "IS" in labels])


def listed_names(names) -> str:
    """Names as the prose lists them: "A", "A and B", "A, B and C"."""
    return ", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else names[0]


PP_N2_DIFFS_200K = diffs_200k("PP-N2-v0")
#: the PP N=2 300,000-step bullet's quotes: each scheme's final performance, each minus MADDPG and IS minus each
PP_N2_300K_QUOTES = ([("final", "PP-N2-v0", lab) for lab in AT_300K["PP-N2-v0"]]
                     + [("diff", "PP-N2-v0", a, "MADDPG") for a in AT_300K["PP-N2-v0"] if a != "MADDPG"]
                     + [("diff", "PP-N2-v0", "IS", b) for b in AT_300K["PP-N2-v0"] if b not in ("IS", "MADDPG")])
#: the Fig. 6 300,000-step quotes (PP N=2): MADDPG-p's final performance, IS minus it and it minus MADDPG
FIG6_300K_QUOTES = [q for e in FIG6_300K for q in (("final@", e, "MADDPG-p", 300_000), ("diff@", e, "IS", "MADDPG-p", 300_000),
                                                   ("diff@", e, "MADDPG-p", "MADDPG", 300_000))]
#: the schemes stored at 100,000 steps on CN N=3 (quoted at 100,000 and at 50,000 steps)
CN_N3_100K = SIX
#: and on TJ N=3 (quoted at 100,000 steps, the panel at 50,000)
TJ_N3_100K = SIX
#: and on TJ N=4 (quoted at 100,000 steps, the panel at 50,000)
WORDS = {n: w for n, w in enumerate("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen sixteen "
                                      "seventeen eighteen".split())}
TJ_N4_100K = SIX

#: page -> quantities its prose quotes: ("final", env, label), ("diff", env, a, b) for a minus b,
#: ("early", env, a, b) for a minus b over the first half of the evaluations; ("final@", env, label, steps) and
#: ("diff@", env, a, b, steps) the same as "final" and "diff" from the evaluations up to ``steps`` only (a run
#: continued to a longer budget, quoted also at the budget the others reached)
QUOTED: dict[str, list[tuple]] = {
    "intro.md": [("final@", "PP-N4-v0", lab, 300_000) for lab in PP_N4_PAST_100K]
                + [("final@", "PP-N2-v0", lab, 300_000) for lab in ("ATOC", "IS", "MADDPG")],
    "reproduction.md": at_100k(
        [("final", e, lab) for e in ("PP-N2-v0", "PP-N3-v0", "CN-N3-v0") for lab in SIX]
        + [("final@", "TJ-N4-v0", lab, 50_000) for lab in SIX] + [("final", "TJ-N4-v0", lab) for lab in TJ_N4_100K]
        + [("final@", "TJ-N3-v0", lab, 50_000) for lab in SIX] + [("final", "TJ-N3-v0", lab) for lab in TJ_N3_100K]
        + [("final", e, "MADDPG-p") for e in ("PP-N2-v0", "PP-N3-v0")]
        + [("final", "PP-N3-PO-v0", "IS"), ("final", "TJ-N3-v0", "IS (H=3)"), ("final", "TJ-N3-v0", "IS (H=7)")]
        + [("final@", "TJ-N3-v0", lab, 50_000) for lab in ("IS (H=3)", "IS (H=7)", "IS (no attention)")]
        + [("diff", "TJ-N3-v0", a, "MADDPG") for a in ("IS (H=3)", "IS (H=7)")] + [("diff@", "TJ-N3-v0", "IS (H=7)", "MADDPG", 50_000)]
        + [("early@", "TJ-N3-v0", a, "IS (H=7)", 50_000) for a in ("IS (H=3)", "IS")]
        + [("diff", "PP-N2-v0", a, "MADDPG") for a in ("DIAL", "TarMAC", "ATOC", "IS", "Comm-OA")]
        + [("final@", "PP-N2-v0", lab, 50_000) for lab in PP_N2_100K]
        + [("diff@", "PP-N2-v0", a, "MADDPG", 50_000) for a in ("DIAL", "TarMAC", "ATOC", "IS", "Comm-OA")]
        + [("diff", "PP-N2-v0", "IS", b) for b in ("DIAL", "TarMAC", "Comm-OA", "ATOC")]
        + [("diff", "PP-N3-v0", a, "MADDPG") for a in ("IS", "DIAL", "TarMAC", "ATOC", "Comm-OA")]
        + [("final@", "PP-N3-v0", lab, 50_000) for lab in SIX]
        + [("diff@", "PP-N3-v0", a, "MADDPG", 50_000) for a in ("IS", "DIAL", "TarMAC", "ATOC", "Comm-OA")]
        + [("diff", "PP-N3-v0", "IS", b) for b in ("DIAL", "TarMAC", "ATOC", "Comm-OA")]
        + [("diff", e, "IS", "MADDPG-p") for e in ("PP-N2-v0", "PP-N3-v0")]
        + [q for e in ("PP-N2-v0", "PP-N3-v0") for q in (("final@", e, "MADDPG-p", 50_000), ("diff@", e, "IS", "MADDPG-p", 50_000),
                                                          ("diff@", e, "MADDPG-p", "MADDPG", 50_000))]
        + [("diff", "PP-N2-v0", "MADDPG-p", "MADDPG"), ("diff", "TJ-N3-v0", "IS", "MADDPG"),
           ("diff", "TJ-N3-v0", "Comm-OA", "MADDPG"), ("diff@", "TJ-N3-v0", "Comm-OA", "MADDPG", 50_000)]
        + [("diff", "TJ-N3-v0", a, "MADDPG") for a in ("DIAL", "TarMAC", "ATOC")] + [("diff", "TJ-N3-v0", "IS", b) for b in ("DIAL", "TarMAC", "Comm-OA", "ATOC")]
        + [("diff@", "TJ-N3-v0", "IS", "MADDPG", 50_000)]
        + [("diff", "CN-N3-v0", a, "MADDPG") for a in ("DIAL", "ATOC", "TarMAC", "IS", "Comm-OA")]
        + [("final@", "CN-N3-v0", lab, 50_000) for lab in CN_N3_100K]
        + [("diff@", "CN-N3-v0", a, "MADDPG", 50_000) for a in CN_N3_100K if a != "MADDPG"]
        + [("diff", "CN-N3-v0", "IS", b) for b in SIX if b not in ("IS", "MADDPG")]
        + [("early", "TJ-N3-v0", a, "IS (H=7)") for a in ("IS (H=3)", "IS")]
        + [("final", "TJ-N3-v0", "IS (no attention)"), ("diff", "TJ-N3-v0", "IS", "IS (no attention)"),
           ("diff", "TJ-N3-v0", "IS (no attention)", "MADDPG"), ("early", "TJ-N3-v0", "IS (no attention)", "MADDPG")]
        + [("final@", "TJ-N3-v0", "IS (no attention)", 50_000), ("diff@", "TJ-N3-v0", "IS", "IS (no attention)", 50_000),
           ("diff@", "TJ-N3-v0", "IS (no attention)", "MADDPG", 50_000), ("early@", "TJ-N3-v0", "IS (no attention)", "MADDPG", 50_000)]
        + [("diff", "TJ-N4-v0", "IS", b) for b in SIX if b != "IS"]
        + [("diff", "TJ-N4-v0", a, "MADDPG") for a in SIX if a not in ("IS", "MADDPG")]
        + [("final", "PP-N4-v0", lab) if lab not in PP_N4_200K else ("final@", "PP-N4-v0", lab, 100_000) for lab in PP_N4] + [("final@", "PP-N4-v0", lab, 200_000) for lab in PP_N4_200K] + [("final", "PP-N4-v0", lab) for lab in PP_N4_300K]
        + [("diff", "PP-N4-v0", a, "MADDPG") for a in PP_N4 if a != "MADDPG"] + [("diff@", "PP-N4-v0", "IS", "MADDPG", s) for s in (100_000, 200_000)]
        + [("diff", "PP-N4-v0", "IS", b) for b in PP_N4 if b not in ("IS", "MADDPG")]
        + [("final", "PP-N4-v0", "IS (H=3)"), ("diff", "PP-N4-v0", "IS (H=3)", "MADDPG"), ("diff", "PP-N4-v0", "IS (H=3)", "IS")]
        + [("final@", "PP-N4-v0", "IS (H=3)", 50_000), ("diff@", "PP-N4-v0", "IS (H=3)", "MADDPG", 50_000),
           ("diff@", "PP-N4-v0", "IS (H=3)", "IS", 50_000)]
        + [("final", "PP-N4-v0", "IS (no attention)"), ("diff", "PP-N4-v0", "IS", "IS (no attention)"),
           ("diff", "PP-N4-v0", "IS (no attention)", "MADDPG"), ("early", "PP-N4-v0", "IS (no attention)", "MADDPG")]
        + [("final@", "PP-N4-v0", "IS (no attention)", 50_000), ("diff@", "PP-N4-v0", "IS", "IS (no attention)", 50_000),
           ("diff@", "PP-N4-v0", "IS (no attention)", "MADDPG", 50_000)]
        + [("final", "PP-N4-v0", "IS (H=7)"), ("diff", "PP-N4-v0", "IS (H=7)", "MADDPG"), ("diff", "PP-N4-v0", "IS (H=3)", "IS (H=7)")]
        + [("final@", "PP-N4-v0", lab, 50_000) for lab in PP_N4_100K] + [("diff@", "PP-N4-v0", "IS", "MADDPG", 50_000)]
        + [("diff@", "PP-N4-v0", "TarMAC", "MADDPG", 50_000), ("diff@", "PP-N4-v0", "ATOC", "MADDPG", 50_000)]
        + [("early", "PP-N4-v0", a, "IS (H=7)") for a in ("IS (H=3)", "IS")]
        + [("final@", "PP-N4-v0", "IS (H=7)", 50_000), ("diff@", "PP-N4-v0", "IS (H=7)", "MADDPG", 50_000),
           ("diff", "PP-N4-v0", "IS", "IS (H=7)")] + [("diff@", "PP-N4-v0", a, "IS (H=7)", 50_000) for a in ("IS (H=3)", "IS")]
    ) + at_200k([("final", e, lab) for e in AT_200K for lab in AT_200K[e]] + [q for e in AT_200K for q in diffs_200k(e)]
                + [q for e in FIG6_200K for q in (("final", e, "MADDPG-p"), ("diff", e, "IS", "MADDPG-p"), ("diff", e, "MADDPG-p", "MADDPG"))])
      + PP_N4_FROM_START_QUOTES + PP_N2_300K_QUOTES + FIG6_300K_QUOTES,
    "experiments/fig3.md": at_100k([("final", e, lab) for e in ("CN-N3-v0",) for lab in SIX]
                            + [("final@", "TJ-N4-v0", lab, 50_000) for lab in SIX] + [("final", "TJ-N4-v0", lab) for lab in TJ_N4_100K]
                            + [("final@", "TJ-N3-v0", lab, 50_000) for lab in SIX] + [("final", "TJ-N3-v0", lab) for lab in TJ_N3_100K]
                            + [("final@", "CN-N3-v0", lab, 50_000) for lab in CN_N3_100K]
                            + [("final", "PP-N4-v0", lab) if lab not in PP_N4_200K else ("final@", "PP-N4-v0", lab, 100_000)
                               for lab in PP_N4]
                            + [("final@", "PP-N4-v0", lab, 200_000) for lab in PP_N4_200K] + [("final", "PP-N4-v0", lab) for lab in PP_N4_300K]
                            + [("diff", "PP-N4-v0", "IS", "MADDPG")] + [("diff@", "PP-N4-v0", "IS", "MADDPG", s) for s in (100_000, 200_000)]
                            + [("diff", "PP-N4-v0", "ATOC", "MADDPG")]
                            + [("final@", "PP-N4-v0", lab, 50_000) for lab in PP_N4_100K]
                            + [("diff@", "PP-N4-v0", "IS", "MADDPG", 50_000)]
                            + [("diff", e, "IS", "MADDPG") for e in ("CN-N3-v0", "TJ-N3-v0", "TJ-N4-v0")]
                            + [("diff", "TJ-N3-v0", a, b) for a, b in (("DIAL", "MADDPG"), ("TarMAC", "MADDPG"), ("ATOC", "MADDPG"), ("IS", "DIAL"), ("IS", "TarMAC"), ("IS", "Comm-OA"), ("IS", "ATOC"))]
                            + [("diff@", "TJ-N3-v0", "IS", "MADDPG", 50_000)]
                            + [("diff", "CN-N3-v0", a, "MADDPG") for a in ("DIAL", "TarMAC", "ATOC")]
                            + [("diff@", "CN-N3-v0", a, "MADDPG", 50_000) for a in ("DIAL", "ATOC", "IS")]) + PP_N4_FROM_START_QUOTES,
    "experiments/fig4.md": (
        [("final", "TJ-N3-v0", lab) for lab in ("MADDPG", "IS (H=3)", "IS", "IS (H=7)")]
        + [("final@", "TJ-N3-v0", lab, 50_000) for lab in ("MADDPG", "IS", "IS (H=3)", "IS (H=7)")]
        + [("diff@", "TJ-N3-v0", a, "MADDPG", 50_000) for a in ("IS", "IS (H=3)", "IS (H=7)")]
        + [("early@", "TJ-N3-v0", a, "IS (H=7)", 50_000) for a in ("IS (H=3)", "IS")]
        + [("diff", "TJ-N3-v0", a, "MADDPG") for a in ("IS (H=3)", "IS", "IS (H=7)")]
        + [("early", "TJ-N3-v0", a, "IS (H=7)") for a in ("IS (H=3)", "IS")]
        + [("final", "TJ-N3-v0", "IS (no attention)"), ("diff", "TJ-N3-v0", "IS", "IS (no attention)"),
           ("diff", "TJ-N3-v0", "IS (no attention)", "MADDPG"), ("early", "TJ-N3-v0", "IS (no attention)", "MADDPG")]
        + [("final@", "TJ-N3-v0", "IS (no attention)", 50_000), ("diff@", "TJ-N3-v0", "IS", "IS (no attention)", 50_000),
           ("diff@", "TJ-N3-v0", "IS (no attention)", "MADDPG", 50_000), ("early@", "TJ-N3-v0", "IS (no attention)", "MADDPG", 50_000)]
        + [("final", "PP-N4-v0", lab) for lab in ("IS (H=3)", "IS (H=7)", "IS (no attention)")]
        + [("final@", "PP-N4-v0", lab, 100_000) for lab in PP_N4_200K] + [("final@", "PP-N4-v0", lab, 200_000) for lab in PP_N4_200K] + [("final", "PP-N4-v0", lab) for lab in PP_N4_300K]
        + [("diff@", "PP-N4-v0", "IS", "MADDPG", s) for s in (100_000, 200_000)]
        + [("diff", "PP-N4-v0", "IS (H=7)", "MADDPG")] + [("early", "PP-N4-v0", a, "IS (H=7)") for a in ("IS (H=3)", "IS")]
        + [("final@", "PP-N4-v0", lab, 50_000) for lab in ("MADDPG", "IS")] + [("diff", "PP-N4-v0", "IS", "MADDPG")]
        + [("final@", "PP-N4-v0", "IS (H=3)", 50_000), ("diff@", "PP-N4-v0", "IS (H=3)", "MADDPG", 50_000)]
        + [("diff", "PP-N4-v0", "IS (H=3)", "MADDPG"), ("diff", "PP-N4-v0", "IS", "IS (no attention)"),
           ("diff", "PP-N4-v0", "IS (no attention)", "MADDPG"), ("early", "PP-N4-v0", "IS (no attention)", "MADDPG")]
        + [("final@", "PP-N4-v0", "IS (no attention)", 50_000)]
        + [("final@", "PP-N4-v0", "IS (H=7)", 50_000), ("diff@", "PP-N4-v0", "IS (H=7)", "MADDPG", 50_000)]
    ),
    "experiments/fig5.md": at_200k([("final", "PP-N3-v0", "IS")]),  # the 200,000-step run, Table 1's (TABLE1_STEPS)
    "experiments/fig6.md": at_100k(
        [("final", e, lab) for e in ("PP-N2-v0", "PP-N3-v0") for lab in ("MADDPG", "MADDPG-p", "IS")]
        + [("final@", "PP-N2-v0", lab, 50_000) for lab in ("MADDPG", "IS")] + [("diff@", "PP-N2-v0", "IS", "MADDPG", 50_000)]
        + [("final@", "PP-N3-v0", lab, 50_000) for lab in ("MADDPG", "IS")] + [("diff@", "PP-N3-v0", "IS", "MADDPG", 50_000)]
        + [q for e in ("PP-N2-v0", "PP-N3-v0") for q in (("final@", e, "MADDPG-p", 50_000), ("diff@", e, "IS", "MADDPG-p", 50_000),
                                                          ("diff@", e, "MADDPG-p", "MADDPG", 50_000))]
        + [("diff", e, a, b) for e in ("PP-N2-v0", "PP-N3-v0") for a, b in (("IS", "MADDPG-p"), ("MADDPG-p", "MADDPG"),
                                                                          ("IS", "MADDPG"))]
    ) + [("final@", e, lab, 200_000) for e in ("PP-N2-v0", "PP-N3-v0") for lab in ("MADDPG", "MADDPG-p", "IS")]
      + [("diff@", e, a, b, 200_000) for e in ("PP-N2-v0", "PP-N3-v0")
         for a, b in (("IS", "MADDPG-p"), ("MADDPG-p", "MADDPG"), ("IS", "MADDPG"))]
      + [("final@", "PP-N2-v0", lab, 300_000) for lab in ("MADDPG", "IS")] + [("diff@", "PP-N2-v0", "IS", "MADDPG", 300_000)]
      + FIG6_300K_QUOTES,
}


@pytest.fixture(scope="module")
def short_runs():
    return load_results(BOOK / "results", recipe="short")


@pytest.fixture(scope="module")
def table1_runs():
    """The runs the table1 notebook reads under the book profile, its own calls: IS on both tasks and MADDPG beside
    it (``baseline_experiments``), each seed from its longest run up to the profile's ``longer_profile``
    (is_core.experiments.TABLE1_STEPS, the longest budget both tasks are stored at)."""
    from is_core.book import PROFILES
    from is_core.sweep import runs_to_evaluate

    p = PROFILES["book"]["table1"]
    args = (p["profile"], BOOK / "results", p["longer_profile"])
    base = runs_to_evaluate(["table1-maddpg"], *args, schemes=["maddpg"], train_missing=False)
    return pd.concat([base, runs_to_evaluate(p["experiments"], *args, train_missing=False)], ignore_index=True)


def quoted_values(df, quantity: tuple) -> tuple:
    """The per-seed values behind ``quantity`` (see :data:`QUOTED`): ``(x,)`` for a final performance,
    ``(a, b)`` for a difference."""
    kind, env, *labels = quantity
    if kind.endswith("@"):  # the same quantity from the evaluations up to a budget
        *labels, steps = labels
        df = report.one_run_per_seed(df)  # each seed's longest run first, then its evaluations up to the budget
        return quoted_values(df[df["step"] <= steps], (kind[:-1], env, *labels))
    if kind == "final":
        x = report.final_per_seed(df, env, labels[0])
        assert x is not None and len(x) == 5, f"{labels[0]} on {env}: not stored with 5 seeds"
        return (x,)
    pair = report.final_pair if kind == "diff" else report.early_pair  # at the steps both reached
    a, b, _ = pair(df, env, *labels)
    assert a is not None and b is not None, f"{labels} on {env}: not stored"
    return (a, b)


def as_quote(values: tuple) -> str:
    """:func:`quoted_values` as the prose quotes them."""
    return report.quote(*values) if len(values) == 1 else report.quote_difference(*values)


def quoted_text(df, quantity: tuple) -> str:
    """The string the prose must contain for ``quantity`` (see :data:`QUOTED`)."""
    return as_quote(quoted_values(df, quantity))


def test_the_quote_format_is_the_books():
    import numpy as np

    assert report.quote(np.array([1.0, 2.0, 3.0])) == "2.0 [-0.5, 4.5]"
    assert report.quote_difference(np.array([3.0, 4.0, 5.0]), np.array([1.0, 2.0, 3.0])) == "2.0 [-0.3, 4.3]"


@pytest.mark.parametrize("page", sorted(QUOTED))
def test_every_number_the_page_quotes_is_the_stored_runs(page, short_runs):
    text = (BOOK / page).read_text()
    wrong = [f"{q}: the runs give {s!r}" for q in QUOTED[page] if (s := quoted_text(short_runs, q)) not in text]
    assert not wrong, f"book/{page} quotes numbers the stored runs do not give:\n" + "\n".join(wrong)


def quoted_fewer_times_than_alike_quantities(text: str, quotes: list[tuple[str, tuple]]) -> list[str]:
    """Each quote is looked for anywhere on its page, so two different quantities whose quotes are the same
    string would pass with one quoted and the other misquoted. ``quotes`` holds (quote, per-seed values) per
    quantity; this lists each string the page holds fewer times than the different quantities that give it
    (quantities with the same per-seed values are one quantity)."""
    alike: dict[str, set] = {}
    for s, values in quotes:
        alike.setdefault(s, set()).add(tuple(tuple(round(float(v), 9) for v in x) for x in values))
    # a string no quantity shares is the other test's (test_every_number_the_page_quotes_is_the_stored_runs)
    return [f"{s!r}: {len(v)} quantities, {times_quoted(text, s)} on the page" for s, v in alike.items() if 1 < len(v) > times_quoted(text, s)]


def times_quoted(text: str, quote: str) -> int:
    """How many times ``quote`` stands on its own in ``text``: not as the tail of a longer number ("8.3 [1.0, 2.0]"
    inside "18.3 [1.0, 2.0]", "0.1 [..]" inside "-0.1 [..]") nor followed by another digit."""
    return len(re.findall(r"(?<![\d.+-])" + re.escape(quote) + r"(?!\d)", text))


def test_a_string_two_quantities_share_must_be_quoted_for_each():
    # round 2's misquote: H=3 and H=5 minus H=7 over the first half both gave -0.1 [-1.0, 0.7]; the page
    # quoted one right and the other as -0.1 [-1.2, 0.9], and the anywhere-on-the-page check passed
    h3, h5, h7 = (1.0, 2.0, 3.0), (1.5, 2.5, 3.5), (1.1, 2.1, 3.1)
    quotes = [("-0.1 [-1.0, 0.7]", (h3, h7)), ("-0.1 [-1.0, 0.7]", (h5, h7))]
    misquoted = "H=3 and H=5 minus H=7: -0.1 [-1.2, 0.9] and -0.1 [-1.0, 0.7]"
    assert quoted_fewer_times_than_alike_quantities(misquoted, quotes) == ["'-0.1 [-1.0, 0.7]': 2 quantities, 1 on the page"]
    assert quoted_fewer_times_than_alike_quantities("-0.1 [-1.0, 0.7] and -0.1 [-1.0, 0.7]", quotes) == []
    # the same quantity asked for twice (say, at 100,000 steps and as the run's final) is one quantity
    assert quoted_fewer_times_than_alike_quantities("-0.1 [-1.0, 0.7]", [quotes[0], quotes[0]]) == []
    # a longer number that ends in the quote is not a quote of it
    assert quoted_fewer_times_than_alike_quantities("-0.1 [-1.0, 0.7] and 1-0.1 [-1.0, 0.7]", quotes) != []
    tail = [("8.3 [1.0, 2.0]", (h3,)), ("8.3 [1.0, 2.0]", (h5,))]
    assert quoted_fewer_times_than_alike_quantities("18.3 [1.0, 2.0] and 8.3 [1.0, 2.0]", tail) == ["'8.3 [1.0, 2.0]': 2 quantities, 1 on the page"]
    assert quoted_fewer_times_than_alike_quantities("-8.3 [1.0, 2.0], 8.3 [1.0, 2.0]0 and 8.3 [1.0, 2.0]", tail) != []
    assert quoted_fewer_times_than_alike_quantities("(8.3 [1.0, 2.0]) and 8.3 [1.0, 2.0].", tail) == []


@pytest.mark.parametrize("page", sorted(QUOTED))
def test_quantities_that_quote_alike_are_each_quoted(page, short_runs):
    text = (BOOK / page).read_text()
    quotes = [(as_quote(v), v) for v in (quoted_values(short_runs, q) for q in QUOTED[page])]
    short = quoted_fewer_times_than_alike_quantities(text, quotes)
    assert not short, f"book/{page} quotes a string fewer times than the quantities that give it:\n" + "\n".join(short)


def test_the_reproduction_page_quotes_table1s_weights_as_the_stored_is_runs_give_them(table1_runs):
    from is_core.experiments import TABLE1_NAMES, table1_weights

    runs = table1_runs[table1_runs["env"].isin(list(TABLE1_NAMES)) & (table1_runs["label"] == "IS")]
    table = table1_weights(BOOK / "results", runs)  # evaluates the stored weights, 10 episodes per seed
    text = (BOOK / "reproduction.md").read_text()
    for name, row in table.iterrows():
        quoted = ", ".join(f"{w:.3f}" for w in row)
        assert quoted in text, f"book/reproduction.md should quote {name}'s weights as {quoted}"
    # the verdicts by the rule (the named steps each ahead of every other by 0.01): claim 20 reproduced, narrowly; claim 19 not
    fo, po = (table.loc[n].to_numpy() for n in TABLE1_NAMES.values())
    lead_po = min(po[0], po[1]) - po[2:].max()
    assert 0.01 <= lead_po < 0.02 and abs(po[1] - po[2] - lead_po) < 1e-12 and (po[:-1] > po[1:]).all()
    assert f"with $k+1$ ahead of $k+2$ by {lead_po:.3f}, past the rule's 0.01 (the paper's lead is 0.05): claim 20 is *reproduced*, narrowly" in text
    # per seed (the same 10 episodes each): the lead of k and k+1 over every other step
    import torch

    from is_core.train import evaluate, load_learner

    learner, cfg = load_learner(BOOK / "results" / TABLE1_IS["PP-N3-PO-v0"])
    w = torch.as_tensor(evaluate(learner, cfg.env, cfg.seeds, 10, cfg.eval_seed, record=True)["attention"]).mean(dim=(0, 2, 3))
    leads = [float(torch.minimum(r[0], r[1]) - r[2:].max()) for r in w]
    assert (f"per seed the lead is {min(leads):.3f} to {max(leads):.3f}, past 0.01 on {sum(x >= 0.01 for x in leads)} of the five;"
            .replace("on 3 of", "on three of")) in text
    assert min(fo[0], fo[4]) - fo[1:4].max() < 0.01 and fo.argmin() == 4
    assert f"Fully observable, $k$ leads $k+1$ by {fo[0] - fo[1]:.3f} but $k+4$ is the least attended step" in text
    assert "so claim 19 is *not reproduced*" in text


def test_the_reproduction_page_quotes_the_aggregate_view_as_the_stored_runs_give_it(short_runs):
    """The bullet "Across settings (aggregate)" quotes the notebook's aggregate view (same labels,
    references, last evaluations and seeded bootstrap): every scheme's IQM with its interval, IS's
    probability of improvement over MADDPG with its interval and over each other baseline."""
    from is_core.aggregate import aggregate_view
    from is_core.train import reference_returns

    refs = {e: reference_returns(e) for e in short_runs["env"].unique()}
    iqm, imp, used = aggregate_view(short_runs, SIX, refs)  # the notebook's last=3 and reps=2000 are the defaults
    over_maddpg = imp[imp["baseline"] == "MADDPG"].iloc[0]
    text = (BOOK / "reproduction.md").read_text()
    bullet = next(line for line in text.splitlines() if line.startswith("- **Across settings (aggregate).**"))
    wanted = [f"{r.label} {r.iqm:.3f} [{r.low:.3f}, {r.high:.3f}]" for r in iqm.itertuples()]
    for r in imp.itertuples():
        wanted.append(f"MADDPG {r.probability:.2f} [{r.low:.2f}, {r.high:.2f}]" if r.baseline == "MADDPG"
                      else f"{r.baseline} {r.probability:.2f}")
    # a quote followed by a digit is another number (0.41 inside 0.415), not this one
    wrong = [w for w in wanted if not re.search(re.escape(w) + r"(?!\d)", bullet)]
    assert len(used) >= 4 and not wrong, f"the aggregate over {used} gives {wrong}, not quoted in book/reproduction.md"
    words = {4: "four", 5: "five", 6: "six"}
    assert f"Over the {words[len(used)]} complete settings" in bullet
    # the bullet's reading of PP N=4's share: IS's probability of improvement over MADDPG on that setting alone
    from is_core.aggregate import probability_of_improvement, score_matrices

    scores, envs = score_matrices(short_runs, SIX, refs)
    k = envs.index("PP-N4-v0")
    p4 = probability_of_improvement(scores["IS"][:, [k]], scores["MADDPG"][:, [k]])
    assert f"a run of IS beats one of MADDPG in {p4:.0%} of the pairs at 100,000 steps" in bullet
    d4 = report.one_run_per_seed(short_runs[short_runs["env"] == "PP-N4-v0"])
    at50, _ = score_matrices(d4[d4["step"] <= 50_000], SIX, refs, envs=["PP-N4-v0"])
    assert "at 50,000 steps, where neither scheme had learned" in bullet
    # the same view with PP N=4's stored 100,000-step MADDPG run (then IS's too), the replicates the 200,000-step runs replaced
    def without(*runs):
        d = short_runs[~short_runs["run"].isin(runs)]
        iqm0, imp0, _ = aggregate_view(d, SIX, refs)
        assert iqm0["iqm"].round(3).equals(iqm["iqm"].round(3))  # "the IQMs the same each time"
        r0 = imp0[imp0["baseline"] == "MADDPG"].iloc[0]
        s0, e0 = score_matrices(d, SIX, refs)
        return r0, probability_of_improvement(s0["IS"][:, [e0.index("PP-N4-v0")]], s0["MADDPG"][:, [e0.index("PP-N4-v0")]])

    (m0, pm), (b0, pb) = without(PP_N4_MADDPG_300K, PP_N4_MADDPG_200K), without(PP_N4_MADDPG_300K, PP_N4_MADDPG_200K, PP_N4_IS_300K, PP_N4_IS_200K)
    assert max(m0.low, b0.low, over_maddpg.low) < 0.5  # "no interval of these three lies above 0.5"
    # before PP N=2 was scored at 300,000 steps, the replicate moved the interval's lower end across 0.5
    h0, hi0, _ = aggregate_view(before_pp_n2_at_300k(short_runs[~short_runs["run"].isin([PP_N4_MADDPG_300K, PP_N4_MADDPG_200K])]), SIX, refs)
    h = hi0[hi0["baseline"] == "MADDPG"].iloc[0]
    assert h.low > 0.5
    assert (f"the probability over MADDPG is {m0.probability:.2f} [{m0.low:.2f}, {m0.high:.2f}], and with both "
            f"stored replicates {b0.probability:.2f} [{b0.low:.2f}, {b0.high:.2f}], the IQMs the same each time: until PP $N=2$ was "
            f"scored at 300,000 steps, the first of these lay just above 0.5 ({h.probability:.2f} [{h.low:.2f}, {h.high:.2f}])") in bullet
    assert "with PP $N=2$ scored at 300,000 steps, no interval of these three lies above 0.5." in bullet
    budgets = {e: min(short_runs[(short_runs["env"] == e) & (short_runs["label"] == lab)]["step"].max() for lab in SIX) for e in used}
    assert budgets == {"PP-N2-v0": 300_000, "PP-N3-v0": 200_000} | {e: 100_000 for e in used if e not in ("PP-N2-v0", "PP-N3-v0")}
    assert ("Every setting is scored at the budget all six schemes reached on it: PP $N=2$ at 300,000 steps, PP $N=3$ at 200,000, "
            "the other four at 100,000.") in bullet
    # the settings scored at 200,000 steps once all six were stored there, one after the other: PP N=2 (the view with it,
    # and PP N=3, cut at 100,000 steps against the view with PP N=3 only cut there), then PP N=3 (against the full view)
    d2 = before_pp_n2_at_300k(short_runs)  # the view before PP N=2 was scored at 300,000 steps
    iqm_b, imp_b, _ = aggregate_view(d2, SIX, refs)
    before = imp_b[imp_b["baseline"] == "MADDPG"].iloc[0]
    scores_b, envs_b = score_matrices(d2, SIX, refs)

    def cut_at_100k(*envs):
        return aggregate_view(d2[~d2["env"].isin(envs) | (d2["step"] <= 100_000)], SIX, refs)[:2]

    (iqm1, imp1), (iqm2, imp2) = cut_at_100k("PP-N2-v0", "PP-N3-v0"), cut_at_100k("PP-N3-v0")
    r1, r2 = (i[i["baseline"] == "MADDPG"].iloc[0] for i in (imp1, imp2))
    rise = iqm2.set_index("label")["iqm"] - iqm1.set_index("label")["iqm"]
    assert (rise > 0).all() and list(rise.sort_values(ascending=False).index[:3]) == ["DIAL", "Comm-OA", "MADDPG"]
    assert rise.idxmin() == "IS" and rise[["DIAL", "Comm-OA", "MADDPG"]].round(2).eq(0.04).all()
    i1, i2 = iqm1.set_index("label")["iqm"], iqm2.set_index("label")["iqm"]
    k2 = envs_b.index("PP-N2-v0")
    assert (f"where they are level (a run of IS beats one of MADDPG in {probability_of_improvement(scores_b['IS'][:, [k2]], scores_b['MADDPG'][:, [k2]]):.0%} "
            f"of the pairs), took the probability over MADDPG from {r1.probability:.2f} [{r1.low:.2f}, {r1.high:.2f}] to {r2.probability:.2f} "
            f"[{r2.low:.2f}, {r2.high:.2f}] and raised every IQM, DIAL's, Comm-OA's and MADDPG's by about 0.04 (from "
            + ", ".join(f"{i1[k]:.3f} to {i2[k]:.3f}" for k in ("DIAL", "Comm-OA", "MADDPG"))
            + f") and IS's least (from {i1['IS']:.3f} to {i2['IS']:.3f})") in bullet
    assert list(iqm1["label"]) == list(iqm2["label"]) == list(iqm_b["label"]) == list(iqm["label"]) == list(SIX)
    k3, r3, ib = envs.index("PP-N3-v0"), imp_b.set_index("baseline"), iqm_b.set_index("label")["iqm"]
    rise3 = ib - i2
    assert [f"{before[k]:.2f}" for k in ("probability", "low", "high")] == [f"{r2[k]:.2f}" for k in ("probability", "low", "high")]  # "left ... at"
    assert (f"PP $N=3$ scored at 200,000 steps, once ATOC was stored there too, where IS is ahead of MADDPG (a run of IS beats one of MADDPG in "
            f"{probability_of_improvement(scores['IS'][:, [k3]], scores['MADDPG'][:, [k3]]):.0%} of the pairs), left the probability over MADDPG at "
            f"{before.probability:.2f} [{before.low:.2f}, {before.high:.2f}], raised every IQM by {rise3.min():.2f} to {rise3.max():.2f}, ATOC's most (from "
            f"{i2['ATOC']:.3f} to {ib['ATOC']:.3f}) and DIAL's least (from {i2['DIAL']:.3f} to "
            f"{ib['DIAL']:.3f}), and took IS's probability of beating ATOC from "
            f"{imp2.set_index('baseline').loc['ATOC', 'probability']:.2f} to {r3.loc['ATOC', 'probability']:.2f}.") in bullet
    assert rise3.idxmax() == "ATOC" and rise3.idxmin() == "DIAL"
    # then PP N=2 scored at 300,000 steps, once all six were stored there (against the view with it at 200,000)
    rise2 = iqm.set_index("label")["iqm"] - ib
    p2 = probability_of_improvement(scores["IS"][:, [envs.index("PP-N2-v0")]], scores["MADDPG"][:, [envs.index("PP-N2-v0")]])
    assert (f"PP $N=2$ scored at 300,000 steps, once all six were stored there, where they are still level (a run of IS beats one of "
            f"MADDPG in {p2:.0%} of the pairs), took the probability over MADDPG from {before.probability:.2f} [{before.low:.2f}, "
            f"{before.high:.2f}] to {over_maddpg.probability:.2f} [{over_maddpg.low:.2f}, {over_maddpg.high:.2f}] and moved no IQM by "
            f"more than {rise2.abs().max():.3f}.") in bullet
    assert (f"across settings IS is not told apart from MADDPG by this measure ({over_maddpg.probability:.2f} [{over_maddpg.low:.2f}, "
            f"{over_maddpg.high:.2f}])") in bullet
    assert f"{pm:.0%} with MADDPG's stored replicate)" in bullet
    assert f"none of whose seeds had taken off, {pb:.0%}; so" in bullet
    atoc_high = imp.set_index("baseline").loc["ATOC", "high"]
    assert (imp["low"] < 0.5).all() and (imp["high"] > 0.5).all() and atoc_high == imp["high"].min()
    assert f"none of the five intervals excludes 0.5, ATOC's reaching {atoc_high:.2f})" in bullet
    assert f"it was {probability_of_improvement(at50['IS'], at50['MADDPG']):.0%}, and with the stored replicate" in bullet


def first_past_30(curves) -> dict[int, int]:
    """Per seed (the columns of ``curves``, evaluation returns indexed by step), the first step whose return passed
    30, the PP N=4 bullets' "took off"; seeds that never did are left out."""
    return {int(k): int(c[c > 30].index.min()) for k, c in curves.items() if (c > 30).any()}


def pp_n4_longest(short_runs, label: str, run: str):
    """PP N=4's ``label`` read from its 300,000-step run ``run`` (the pages' seeds for it): the runs one per seed, its
    rows, the reference returns, each seed's final performance, the mean's share of the span from random actions to the
    heuristic, the curves (evaluation return by step and seed) and the 250,000-step reading as the pages quote it."""
    from types import SimpleNamespace

    from is_core.train import reference_returns

    d = report.one_run_per_seed(short_runs[short_runs["env"] == "PP-N4-v0"])
    g = d[d["label"] == label]
    assert set(g["run"]) == {run} and g["step"].max() == 300_000
    ref = reference_returns("PP-N4-v0")
    x = report.final_per_seed(d, "PP-N4-v0", label)
    return SimpleNamespace(d=d, g=g, ref=ref, x=x, share=(x.mean() - ref["random"]) / (ref["heuristic"] - ref["random"]),
                           curves=g.pivot(index="step", columns="seed", values="eval_return"),
                           finals=", ".join(f"{v:.1f}" for v in x[:-1]) + f" and {x[-1]:.1f}",
                           at250=report.quote(report.final_per_seed(d[d["step"] <= 250_000], "PP-N4-v0", label)))


def after_50k_sentence(means, label: str, since: int, random: float, name: str) -> str:
    """The PP N=4 bullets' sentence on a variant's 5-seed mean after 50,000 steps: at how many evaluations it
    passed random actions' return, every one from ``since`` on (checked here), the mean there and at 100,000."""
    late = means.loc[label].loc[52_500:]
    before = late.index[late.index.get_loc(since) - 1]
    assert (late.loc[since:] > random).all() and not (late.loc[before] > random), f"{label}: above random from {since:,} on"
    return (f"{name}'s mean passed 6.2 at {int((late > random).sum())} of the {len(late)} evaluations after 50,000 steps, every one "
            f"from {since:,} steps on ({late.loc[since]:.2f} there, {late.loc[100_000]:.2f} at 100,000)")


def test_the_pp_n4_bullet_names_every_evaluation_above_random_actions(short_runs):
    """reproduction.md says which PP N=4 evaluations (mean over the 5 seeds) passed random actions'
    return; recompute them from the stored runs and the environment's reference returns."""
    from is_core.train import reference_returns

    random = reference_returns("PP-N4-v0")["random"]
    longest = report.one_run_per_seed(short_runs[short_runs["env"] == "PP-N4-v0"])  # a seed's longest run only
    ends = longest[longest["label"].isin(SIX)].groupby("label")["step"].max()
    assert set(ends.items()) == {(lab, 300_000 if lab in PP_N4_PAST_100K else 200_000 if lab in PP_N4_200K else 100_000) for lab in PP_N4_100K}
    d = longest[longest["step"] <= 100_000]  # this bullet: the panel up to the 100,000 steps all six reached
    means = d.groupby(["label", "step"])["eval_return"].mean()
    above = means[means > random]
    text = (BOOK / "reproduction.md").read_text()
    assert f"random actions {random:.1f}" in text
    fig3 = above[above.index.get_level_values("label").isin(SIX)]
    early = fig3[fig3.index.get_level_values("step") <= 50_000]  # up to 50,000 steps: the panel's common budget
    assert sorted(early.index) == sorted([("ATOC", 15_000), ("ATOC", 17_500), ("IS", 12_500), ("IS", 17_500), ("IS", 50_000),
                                          ("TarMAC", 17_500), ("TarMAC", 30_000)])
    assert (f"IS's at 12,500, 17,500 and 50,000 steps ({above[('IS', 12_500)]:.2f}, {above[('IS', 17_500)]:.2f} and "
            f"{above[('IS', 50_000)]:.2f})") in text
    assert f"TarMAC's at 17,500 and 30,000 steps ({above[('TarMAC', 17_500)]:.2f} and {above[('TarMAC', 30_000)]:.2f})" in text
    words = {6: "six", 9: "nine", 10: "ten", 16: "16", 18: "18", 20: "20"}
    assert f"ATOC's at 15,000 and 17,500 steps ({above[('ATOC', 15_000)]:.2f} and {above[('ATOC', 17_500)]:.2f})" in text
    atoc = means.loc["ATOC"].loc[52_500:]  # ATOC after 50,000 steps: above random from 62,500 steps on
    assert (atoc.loc[62_500:] > random).all() and not (atoc.loc[60_000] > random)
    assert (f"passed 6.2 at {words[int((atoc > random).sum())]} of the {words[len(atoc)]} evaluations after 50,000 steps, "
            f"every one from 62,500 steps on ({atoc.loc[62_500]:.2f} there, {atoc.loc[100_000]:.2f} at 100,000)") in text
    finals = report.final_per_seed(d, "PP-N4-v0", "ATOC")
    assert "its seeds end at a final performance of " + ", ".join(f"{x:.1f}" for x in finals[:-1]) + f" and {finals[-1]:.1f}" in text
    late = {lab: sorted(s for (l, s) in fig3.index if l == lab and s > 50_000) for lab in PP_N4_100K}
    assert late["MADDPG"] == [77_500, 80_000, 95_000, 97_500, 100_000]
    assert late["DIAL"] == [90_000, 95_000] and late["Comm-OA"] == [87_500, 97_500]
    assert late["IS"] == [70_000, 72_500] + list(range(77_500, 100_001, 2_500))
    after = means.loc["IS"].loc[77_500:]
    assert (f"passed 6.2 at 70,000 and 72,500 steps ({above[('IS', 70_000)]:.2f} and {above[('IS', 72_500)]:.2f}) and at every one "
            f"of the {words[len(after)]} evaluations from 77,500 steps on, highest at {after.idxmax():,} steps ({after.max():.2f}) "
            f"and {after.loc[100_000]:.2f} at 100,000") in text
    is_curves = d[d["label"] == "IS"].pivot(index="step", columns="seed", values="eval_return")
    took_off = first_past_30(is_curves)
    assert took_off == {2: 92_500, 3: 97_500}
    assert (f"seeds 2 and 3 first passing a return of 30 at 92,500 and 97,500 steps (peaks {is_curves[2].max():.1f} and "
            f"{is_curves[3].max():.1f})") in text
    m = above.loc["MADDPG"]
    assert (f"MADDPG's passed 6.2 at 77,500, 80,000 and 95,000 steps ({m[77_500]:.2f}, {m[80_000]:.2f} and {m[95_000]:.2f}) and "
            f"at its last two evaluations, 97,500 and 100,000 steps ({m[97_500]:.2f} and {m[100_000]:.2f})") in text
    maddpg_curves = d[d["label"] == "MADDPG"].pivot(index="step", columns="seed", values="eval_return")
    assert first_past_30(maddpg_curves) == {4: 97_500}
    assert f"where its seed 4 took off (first passing a return of 30 at 97,500 steps, evaluated at {maddpg_curves.loc[100_000, 4]:.1f} at 100,000)" in text
    maddpg_seeds = report.final_per_seed(d, "PP-N4-v0", "MADDPG")
    assert ("its seeds end at a final performance of " + ", ".join(f"{x:.1f}" for x in maddpg_seeds[:-1])
            + f" and {maddpg_seeds[-1]:.1f}, so its interval is wide and reaches below random actions") in text
    # MADDPG's stored 100,000-step run, the replicate its 200,000-step run replaced
    old = short_runs[short_runs["run"] == PP_N4_MADDPG_100K].groupby("step")["eval_return"].mean().loc[52_500:]
    assert list(old[old > random].index) == [85_000, 97_500]
    assert f"passed 6.2 only at 85,000 and 97,500 steps, {old[85_000]:.2f} and {old[97_500]:.2f}, with no seed far above random actions" in text
    assert short_runs[short_runs["run"] == PP_N4_MADDPG_100K]["eval_return"].max() < 30
    assert f"DIAL's at 90,000 and 95,000 steps ({above[('DIAL', 90_000)]:.2f} and {above[('DIAL', 95_000)]:.2f})" in text
    assert f"Comm-OA's at 87,500 and 97,500 steps ({above[('Comm-OA', 87_500)]:.2f} and {above[('Comm-OA', 97_500)]:.2f})" in text
    # TarMAC after 50,000 steps: how many evaluations passed random, its last two, and its seeds' final performance
    tarmac = means.loc["TarMAC"].loc[52_500:]
    assert f"passed 6.2 at {words[int((tarmac > random).sum())]} of the {words[len(tarmac)]} evaluations after 50,000 steps" in text
    assert f"ends at {tarmac.loc[97_500]:.2f} and {tarmac.loc[100_000]:.2f} (97,500 and 100,000 steps)" in text
    per_seed = report.final_by_seed(d, "PP-N4-v0", "TarMAC")
    seeds_text = ", ".join(f"{x:.1f}" for x in per_seed.iloc[:-1]) + f" and {per_seed.iloc[-1]:.1f}"
    assert f"final performance per seed {seeds_text}" in text
    assert sorted(per_seed[per_seed > 3 * random * 0.9].index) == [2, 4]  # "seeds 2 and 4 at about three times random"
    is_seeds = report.final_by_seed(d, "PP-N4-v0", "IS")
    assert is_seeds.min() < random and ("its seeds end at a final performance of " + ", ".join(f"{x:.1f}" for x in is_seeds.iloc[:-1])
                                        + f" and {is_seeds.iloc[-1]:.1f}, so its interval is wide") in text
    stored = short_runs[short_runs["run"] == PP_N4_IS_100K]  # its replicate
    stored_seeds = report.final_by_seed(stored, "PP-N4-v0", "IS")
    assert f"had no seed far above random actions there (final performance {stored_seeds.min():.1f} to {stored_seeds.max():.1f})" in text
    fig3_text = (BOOK / "experiments" / "fig3.md").read_text()
    assert f"(final performance {per_seed.loc[2]:.1f} and {per_seed.loc[4]:.1f}" in fig3_text
    assert f"its seed mean ends at {tarmac.loc[100_000]:.2f}" in fig3_text
    maddpg = d[d["label"] == "MADDPG"]
    assert f"mean $Q$ rose on to {maddpg[maddpg['step'] == 100_000]['q_mean'].mean():.2f}" in text
    is_runs = d[d["label"] == "IS"]
    assert f"mean $Q$ {is_runs[is_runs['step'] == 100_000]['q_mean'].mean():.2f} at 100,000" in text
    # the critics' mean Q at 12,500 and at 50,000 steps, lowest and highest over the six schemes
    q = d[d["label"].isin(SIX)].groupby(["step", "label"])["q_mean"].mean()
    assert f"from {q[12_500].min():.2f}-{q[12_500].max():.2f} at 12,500 steps to {q[50_000].min():.2f}-{q[50_000].max():.2f} at 50,000" in text
    assert f"on to {q[100_000].min():.2f}-{q[100_000].max():.2f} at 100,000 for the six" in text
    # beside it, the authors' own code on PP N=2 at 80,000 steps (../shared/anchors, copied into the package's data)
    from is_core import parity

    auth = parity.load_anchors().set_index(["step", "seed"]).loc[80_000]
    assert (f"their mean $Q$ {auth.loc[0, 'q_mean']:.1f} and {auth.loc[1, 'q_mean']:.1f} at 80,000 steps with test returns of "
            f"{auth.loc[0, 'eval_return']:.1f} and {auth.loc[1, 'eval_return']:.1f}") in text
    # Fig. 4's bullet: IS with H=3 on the same setting
    h3 = above[above.index.get_level_values("label") == "IS (H=3)"].droplevel("label")
    assert sorted(h3.loc[:50_000].index) == [15_000, 22_500, 32_500, 40_000]
    assert (f"passed 6.2 at four evaluations up to 50,000 steps, {h3[15_000]:.2f} at 15,000, {h3[22_500]:.2f} at 22,500, "
            f"{h3[32_500]:.2f} at 32,500 and {h3[40_000]:.2f} at 40,000") in text
    assert after_50k_sentence(means, "IS (H=3)", 65_000, random, "$H=3$") in text
    h3_finals = report.final_per_seed(d, "PP-N4-v0", "IS (H=3)")
    assert "its seeds end at a final performance of " + ", ".join(f"{x:.1f}" for x in h3_finals[:-1]) + f" and {h3_finals[-1]:.1f}" in text
    last = d[(d["label"] == "IS (H=3)") & (d["step"] == 100_000)].set_index("seed")["eval_return"]
    assert last.idxmax() == 4 and f"(seed 4 evaluated at {last[4]:.1f} at 100,000 steps)" in text
    h5_best = d[(d["label"] == "IS") & (d["step"] == 100_000)]["eval_return"].max()
    stored_best = stored[stored["step"] == 100_000]["eval_return"].max()
    assert f"$H=5$'s best seed evaluated at {h5_best:.1f} at 100,000 steps, and the stored 100,000-step run's best at {stored_best:.1f}" in text
    fig4_text = (BOOK / "experiments" / "fig4.md").read_text()
    assert (f"seed 4 evaluated at {last[4]:.1f} at 100,000 steps (the best seed of $H=5$ there: {h5_best:.1f}; the stored "
            f"100,000-step run's best: {stored_best:.1f})") in fig4_text
    assert "final performance " + ", ".join(f"{x:.1f}" for x in is_seeds.iloc[:-1]) + f" and {is_seeds.iloc[-1]:.1f})" in fig4_text
    # IS with H=7 and IS without attention
    h7 = above[above.index.get_level_values("label") == "IS (H=7)"].droplevel("label")
    assert list(h7.loc[:50_000].index) == [12_500] and f"that of $H=7$ at one, {h7[12_500]:.2f} at 12,500" in text
    old_h7 = short_runs[short_runs["run"] == "PP-N4-v0__is-H7__50000steps__seeds0-1-2-3-4__short"].groupby("step")["eval_return"].mean()
    old_h7 = old_h7[old_h7 > random]
    assert list(old_h7.index) == [17_500, 22_500, 47_500]
    assert (f"(the stored 50,000-step run's at three, {old_h7[17_500]:.2f} at 17,500, {old_h7[22_500]:.2f} at 22,500 and "
            f"{old_h7[47_500]:.2f} at 47,500)") in text
    assert after_50k_sentence(means, "IS (H=7)", 77_500, random, "$H=7$") in text
    h7_curves = d[d["label"] == "IS (H=7)"].pivot(index="step", columns="seed", values="eval_return")
    assert first_past_30(h7_curves) == {4: 82_500}
    h7_finals = report.final_per_seed(d, "PP-N4-v0", "IS (H=7)")
    h7_text = ", ".join(f"{x:.1f}" for x in h7_finals[:-1]) + f" and {h7_finals[-1]:.1f}"
    assert f"first passed a return of 30 at 82,500 steps (its seeds end at a final performance of {h7_text})" in text
    assert f"$H=7$'s seed 4, at 82,500 steps, final performance {h7_text})" in fig4_text
    na = above[above.index.get_level_values("label") == "IS (no attention)"].droplevel("label")
    assert list(na.loc[:50_000].index) == [22_500, 30_000, 50_000]
    assert f"{na[22_500]:.2f} at 22,500, {na[30_000]:.2f} at 30,000 and {na[50_000]:.2f} at 50,000" in text
    assert after_50k_sentence(means, "IS (no attention)", 67_500, random, "IS without attention") in text
    na_curves = d[d["label"] == "IS (no attention)"].pivot(index="step", columns="seed", values="eval_return")
    assert first_past_30(na_curves) == {1: 80_000, 3: 92_500}
    na_finals = report.final_per_seed(d, "PP-N4-v0", "IS (no attention)")
    na_text = ", ".join(f"{x:.1f}" for x in na_finals[:-1]) + f" and {na_finals[-1]:.1f}"
    assert f"its seeds 1 and 3 first passing a return of 30 at 80,000 and 92,500 steps, and its seeds end at a final performance of {na_text}" in text
    assert f"IS without attention's seeds 1 and 3 at 80,000 and 92,500 steps (final performance {na_text})" in fig4_text
    # its stored 50,000-step run, the replicate of its first 50,000 steps
    old_na = short_runs[short_runs["run"] == "PP-N4-v0__is-H5-noatt__50000steps__seeds0-1-2-3-4__short"]
    old_means = old_na.groupby("step")["eval_return"].mean()
    assert list(old_means[old_means > random].index) == [12_500, 17_500, 50_000]
    assert "where the stored 50,000-step run's passed it at 12,500, 17,500 and 50,000 steps" in text


def stored_and_retrained(short_runs, env: str, label: str):
    """``label``'s stored 5-seed 50,000-step run on ``env`` and the first 50,000 steps of its
    100,000-step run trained from the start (a 3-seed 50,000-step run may be stored beside them)."""
    d = short_runs[(short_runs["env"] == env) & (short_runs["label"] == label)]
    old = d[d["run"].str.contains("__50000steps__seeds0-1-2-3-4__")]
    new = d[d["run"].str.contains("__100000steps__seeds0-1-2-3-4__") & (d["step"] <= 50_000)]
    assert old["step"].max() == 50_000 and new["step"].max() == 50_000, f"{label} on {env}: not both stored"
    return old, new


def test_fig4s_pp_n4_prose_quotes_the_stored_50k_run_its_sharded_run_replaces(short_runs):
    """PP N=4's IS with H=3 at 100,000 steps was trained as seed shards; the pages read its first 50,000
    steps and also quote what the stored 50,000-step run (its own folder) gave."""
    d = short_runs[(short_runs["env"] == "PP-N4-v0") & (short_runs["label"] == "IS (H=3)")]
    old = d[d["run"] == "PP-N4-v0__is-H3__50000steps__seeds0-1-2-3-4__short"]
    quoted = report.quote(report.final_per_seed(old, "PP-N4-v0", "IS (H=3)"))
    assert f"the stored 50,000-step run gave {quoted}" in (BOOK / "reproduction.md").read_text()
    assert f"the stored 50,000-step run gave {quoted}" in (BOOK / "experiments" / "fig4.md").read_text()
    merged = d[d["run"] == "PP-N4-v0__is-H3__100000steps__seeds0-1-2-3-4__short"]
    from is_core.shards import shard_seeds

    assert shard_seeds(BOOK / "results" / merged["run"].iloc[0]) == [(0, 1, 2), (3, 4)]


def test_fig4s_pp_n4_prose_quotes_the_stored_50k_no_attention_run_its_sharded_run_replaces(short_runs):
    """PP N=4's IS without attention at 100,000 steps was trained from the start as seed shards (a replicate);
    the pages read its seeds from it and also quote what the stored 50,000-step run gave, alone and against
    IS and the stored MADDPG run (whose first 50,000 steps its stored 100,000-step run kept)."""
    d = short_runs[short_runs["env"] == "PP-N4-v0"]
    old = report.final_per_seed(d[d["run"] == "PP-N4-v0__is-H5-noatt__50000steps__seeds0-1-2-3-4__short"], "PP-N4-v0", "IS (no attention)")
    longest = report.one_run_per_seed(d[d["label"] == "IS"])  # each seed's longest run, then its first 50,000 steps
    is_ = report.final_per_seed(longest[longest["step"] <= 50_000], "PP-N4-v0", "IS")
    maddpg = report.final_per_seed(d[d["run"] == PP_N4_MADDPG_50K], "PP-N4-v0", "MADDPG")
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    fig4 = " ".join((BOOK / "experiments" / "fig4.md").read_text().split())
    assert f"whose first 50,000 steps are a replicate of the stored 50,000-step run: that run gave {report.quote(old)})" in repro
    assert f"the stored 50,000-step run gave {report.quote(old)})" in fig4
    assert f"{report.quote_difference(is_, old)} with the stored 50,000-step run of IS without attention" in repro
    versus = report.quote_difference(old, maddpg)
    assert f"{versus} between the stored runs, an interval that excludes zero" in repro
    assert f"rather than beside it ({versus}, an interval that excludes zero)" in fig4
    from is_core.shards import shard_seeds

    assert sorted(shard_seeds(BOOK / "results" / "PP-N4-v0__is-H5-noatt__100000steps__seeds0-1-2-3-4__short")) == [(0, 1, 2), (3, 4)]


def test_fig4s_pp_n4_prose_quotes_the_stored_50k_h7_run_its_sharded_run_replaces(short_runs):
    """PP N=4's IS with H=7 at 100,000 steps was trained from the start as seed shards (a replicate); the pages also
    quote the stored 50,000-step run, alone, against the stored MADDPG run and, over the first half, from H=3 and H=5."""
    d = short_runs[short_runs["env"] == "PP-N4-v0"]
    old_run = d[d["run"] == "PP-N4-v0__is-H7__50000steps__seeds0-1-2-3-4__short"]
    old = report.final_per_seed(old_run, "PP-N4-v0", "IS (H=7)")
    maddpg = report.final_per_seed(d[d["run"] == PP_N4_MADDPG_50K], "PP-N4-v0", "MADDPG")
    longest = report.one_run_per_seed(d)
    longest = longest[longest["step"] <= 50_000]
    early = [report.quote_difference(report.early_per_seed(longest, "PP-N4-v0", lab), report.early_per_seed(old_run, "PP-N4-v0", "IS (H=7)"))
             for lab in ("IS (H=3)", "IS")]
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    fig4 = " ".join((BOOK / "experiments" / "fig4.md").read_text().split())
    assert f"a replicate of the stored 50,000-step run: that run gave {report.quote(old)}), without attention" in repro
    assert f"the stored 50,000-step run gave {report.quote(old)}), IS without attention" in fig4
    assert f"the stored 50,000-step runs gave {report.quote_difference(old, maddpg)})" in repro
    assert f"with the stored 50,000-step run of $H=7$, {early[0]} and {early[1]})" in repro
    assert f"({early[0]} and {early[1]} with the stored 50,000-step run of $H=7$)" in fig4
    from is_core.shards import shard_seeds

    assert sorted(shard_seeds(BOOK / "results" / "PP-N4-v0__is-H7__100000steps__seeds0-1-2-3-4__short")) == [(0, 1, 2), (3, 4)]


def test_fig4s_job_times_are_the_logged_ones():
    """book/experiments/fig4.md: the 100,000-step runs of 2026-12-22 as their folders logged them (wall and
    CPU seconds at the last step; the job time, from the sweep's log, within 2.5% above the logged wall
    time), and the PP N=4 H=3 shards' CPU seconds as the merged folder keeps them per shard."""
    from is_core.runs import load_metrics

    text = " ".join((BOOK / "experiments" / "fig4.md").read_text().split())
    quoted = {"is-H3": (2_123, "$H=3$ {job:,} s ({wall:,} s of logged training wall time, {cpu:,} s of CPU time"),
              "is-H7": (2_846, "$H=7$ {job:,} s ({wall:,} s, {cpu:,} s"),
              "is-H5-noatt": (2_405, "IS without attention {job:,} s ({wall:,} s, {cpu:,} s")}
    for variant, (job, pattern) in quoted.items():
        m = load_metrics(BOOK / "results" / f"TJ-N3-v0__{variant}__100000steps__seeds0-1-2-3-4__short")
        last = m[(m["step"] == 100_000) & (m["seed"] == 0)].iloc[0]
        wall, cpu = round(last["wall_time_s"]), round(last["cpu_time_s"])
        assert 1.0 <= job / last["wall_time_s"] <= 1.025 and pattern.format(job=job, wall=wall, cpu=cpu) in text
    m = load_metrics(BOOK / "results" / "PP-N4-v0__is-H3__100000steps__seeds0-1-2-3-4__short")
    cpu = m[m["step"] == 100_000].set_index("seed")["cpu_time_s"]
    assert cpu[0] == cpu[1] == cpu[2] and cpu[3] == cpu[4]  # one process per shard
    assert f"({round(cpu[0]):,} s and {round(cpu[3]):,} s of CPU time) against the dry run's 0.73 h and 0.49 h" in text
    # PP N=4's IS without attention at 100,000 steps: seeds 3-4 (2026-12-23), then seeds 0-2 (2026-12-24), as the merged run logged them
    m = load_metrics(BOOK / "results" / "PP-N4-v0__is-H5-noatt__100000steps__seeds0-1-2-3-4__short")
    last = m[m["step"] == 100_000].set_index("seed")
    assert 1.0 <= 2_320 / last.loc[3, "wall_time_s"] <= 1.025 and 1.0 <= 3_238 / last.loc[0, "wall_time_s"] <= 1.025
    assert (f"2,320 s and 3,238 s ({round(last.loc[3, 'cpu_time_s']):,} s and {round(last.loc[0, 'cpu_time_s']):,} s of CPU time) "
            "against 0.73 h and 1.06 h") in text
    assert "2,320 s and 3,238 s against the dry run's 0.73 h and 1.06 h" in " ".join((BOOK / "rerun.md").read_text().split())
    m = load_metrics(BOOK / "results" / "PP-N4-v0__is-H7__100000steps__seeds0-1-2-3-4__short")
    last = m[m["step"] == 100_000].set_index("seed")
    assert 1.0 <= 3_894 / last.loc[0, "wall_time_s"] <= 1.025 and 1.0 <= 2_743 / last.loc[3, "wall_time_s"] <= 1.025
    assert (f"3,894 s and 2,743 s ({round(last.loc[0, 'cpu_time_s']):,} s and {round(last.loc[3, 'cpu_time_s']):,} s of CPU time) "
            "against 1.22 h and 0.82 h") in text
    # Table 1's partially observable run, trained the same day (book/experiments/table1.md)
    po = load_metrics(BOOK / "results" / "PP-N3-PO-v0__is-H5__100000steps__seeds0-1-2-3-4__short")
    last = po[(po["step"] == 100_000) & (po["seed"] == 0)].iloc[0]
    assert 1.0 <= 2_756 / last["wall_time_s"] <= 1.025
    assert f"(2,756 s, {round(last['cpu_time_s']):,} s of CPU time," in " ".join((BOOK / "experiments" / "table1.md").read_text().split())


def test_the_rerun_page_quotes_the_retrained_comm_oa_run_as_stored(short_runs):
    """book/rerun.md compares PP N=4's Comm-OA run retrained from the start on another machine
    (100,000 steps) with the stored 50,000-step run: same numbers through the warm-up, the sixth
    digit of the mean Q after the first updates, different policies later, 5-seed finals that agree."""
    old, new = stored_and_retrained(short_runs, "PP-N4-v0", "Comm-OA")
    cols = ["eval_return", "train_return", "critic_loss", "q_mean"]
    warm = old[old["step"] < 10_000].merge(new, on=["seed", "step"], suffixes=("", "_new"))
    assert len(warm) and all((warm[c].fillna(0) == warm[c + "_new"].fillna(0)).all() for c in cols)  # the warm-up: identical

    def at(run, step, col):
        return float(run[(run["seed"] == 0) & (run["step"] == step)][col].iloc[0])

    text = (BOOK / "rerun.md").read_text()
    assert f"reads {at(new, 10_000, 'q_mean'):.6f} against the stored {at(old, 10_000, 'q_mean'):.6f}" in text
    assert at(new, 10_000, "q_mean") != at(old, 10_000, "q_mean")
    assert f"an evaluation return of {at(new, 12_500, 'eval_return'):.1f} against {at(old, 12_500, 'eval_return'):.1f}" in text
    stored = report.quote(report.final_per_seed(old, "PP-N4-v0", "Comm-OA"))
    retrained = report.quote(report.final_per_seed(new, "PP-N4-v0", "Comm-OA"))
    assert f"{stored} stored, {retrained} retrained" in text


def test_the_pp_n4_bullet_quotes_the_stored_50k_runs_the_retrained_ones_replace(short_runs):
    """DIAL, TarMAC and Comm-OA on PP N=4 were retrained to 100,000 steps on another machine; the
    bullet also gives what their stored 50,000-step runs said (their own folders, not read elsewhere)."""
    stored = {lab: stored_and_retrained(short_runs, "PP-N4-v0", lab)[0] for lab in ("DIAL", "TarMAC", "Comm-OA")}
    text = (BOOK / "reproduction.md").read_text()
    quotes = [report.quote(report.final_per_seed(run, "PP-N4-v0", lab)) for lab, run in stored.items()]
    assert f"the stored 50,000-step runs of DIAL, TarMAC and Comm-OA gave {quotes[0]}, {quotes[1]} and {quotes[2]}" in text
    maddpg = report.final_per_seed(short_runs[short_runs["run"] == PP_N4_MADDPG_50K], "PP-N4-v0", "MADDPG")  # stored, as TarMAC's
    tarmac = report.final_per_seed(stored["TarMAC"], "PP-N4-v0", "TarMAC")
    assert f"the stored 50,000-step runs gave {report.quote_difference(tarmac, maddpg)}" in text


@pytest.mark.parametrize("env, label, same", [("CN-N3-v0", "MADDPG", True), ("CN-N3-v0", "Comm-OA", True),
                                              ("CN-N3-v0", "ATOC", True), ("CN-N3-v0", "IS", True), ("CN-N3-v0", "TarMAC", True),
                                              ("CN-N3-v0", "DIAL", True), ("PP-N2-v0", "MADDPG", True),
                                              ("PP-N2-v0", "TarMAC", True), ("PP-N2-v0", "Comm-OA", True),
                                              ("PP-N2-v0", "ATOC", True), ("PP-N2-v0", "IS", True), ("PP-N2-v0", "DIAL", False),
                                              ("PP-N3-v0", "MADDPG", True), ("PP-N3-v0", "ATOC", True), ("PP-N3-v0", "IS", True),
                                              ("PP-N3-v0", "DIAL", True), ("PP-N3-v0", "TarMAC", True), ("PP-N3-v0", "Comm-OA", True),
                                              ("PP-N4-v0", "DIAL", False), ("PP-N4-v0", "TarMAC", False),
                                              ("PP-N4-v0", "Comm-OA", False), ("PP-N4-v0", "ATOC", False),
                                              ("PP-N2-v0", "MADDPG-p", True), ("PP-N3-v0", "MADDPG-p", True),
                                              ("TJ-N3-v0", "Comm-OA", True), ("TJ-N3-v0", "MADDPG", True),
                                              ("TJ-N3-v0", "DIAL", True), ("TJ-N3-v0", "TarMAC", True),
                                              ("TJ-N3-v0", "IS", True), ("TJ-N3-v0", "ATOC", True),
                                              ("TJ-N4-v0", "MADDPG", False), ("TJ-N4-v0", "Comm-OA", False),
                                              ("TJ-N4-v0", "DIAL", False), ("TJ-N4-v0", "TarMAC", False),
                                              ("TJ-N4-v0", "ATOC", False), ("TJ-N4-v0", "IS", False),
                                              ("PP-N3-PO-v0", "IS", True), ("TJ-N3-v0", "IS (H=3)", True),
                                              ("TJ-N3-v0", "IS (H=7)", True), ("TJ-N3-v0", "IS (no attention)", True)])
def test_the_rerun_page_says_which_retrained_runs_repeat_the_stored_ones(short_runs, env, label, same):
    """book/rerun.md: the 100,000-step runs trained from the start repeat the stored 50,000-step runs'
    first 50,000 steps bit for bit on CN N=3 and not on PP N=4."""
    old, new = stored_and_retrained(short_runs, env, label)
    m = old.merge(new, on=["seed", "step"], suffixes=("", "_new"))
    assert len(m) == len(old) == 100
    identical = all((m[c].fillna(0) == m[c + "_new"].fillna(0)).all() for c in ("eval_return", "critic_loss", "q_mean", "actor_loss"))
    assert identical == same
    text = (BOOK / "rerun.md").read_text()
    if env == "PP-N3-v0":
        assert "On PP $N=3$ every retrain repeated its stored run bit for bit: MADDPG, ATOC, IS, DIAL, TarMAC and Comm-OA." in text
    if label == "MADDPG-p":
        assert "So did Fig. 6's MADDPG-p on PP $N=2$ and on PP $N=3$, and all six on TJ $N=3$ (MADDPG, DIAL, TarMAC, Comm-OA, ATOC and IS)." in text and "so that forty 100,000-step runs were trained" in text
    if env == "PP-N3-PO-v0" or "(" in label:
        assert ("So did the four trained on 2026-12-22's second fresh machine: Table 1's IS partially observable and Fig. 4's three "
                "TJ $N=3$ variants ($H=3$, $H=7$, without attention).") in text
    assert ("the six on CN $N=3$ (MADDPG, DIAL, TarMAC, Comm-OA, ATOC and IS) repeated the stored runs' first 50,000 steps bit for bit, "
            "the four on PP $N=4$ (DIAL, TarMAC, Comm-OA and ATOC) and all six on TJ $N=4$ did not, and on PP $N=2$ five did (MADDPG, TarMAC, Comm-OA, ATOC "
            "and IS) while DIAL repeated its seeds 0-2 bit for bit and not seeds 3 and 4") in text


def test_the_fig3_page_lists_the_stored_runs_per_setting_and_budget(short_runs):
    """book/experiments/fig3.md's table "What is stored": per setting, the schemes stored with 5 seeds
    at 50,000, 100,000, 200,000 and 300,000 steps, as the stored runs give them."""
    from is_core.report import FIG3_ENVS

    def cell(labels: set) -> str:
        if not labels:
            return "none"
        if labels == set(SIX):
            return "all six schemes"
        if len(labels) == len(SIX) - 1:
            return "all but " + next(lab for lab in SIX if lab not in labels)
        return ", ".join(lab for lab in SIX if lab in labels)

    d = short_runs[short_runs["label"].isin(SIX)]
    ends = d.groupby(["env", "label", "run"]).agg(end=("step", "max"), seeds=("seed", "nunique")).reset_index()
    ends = ends[ends["seeds"] >= 5]
    text = (BOOK / "experiments" / "fig3.md").read_text()
    names = {"PP-N2-v0": "PP $N=2$ (a)", "PP-N3-v0": "PP $N=3$ (b)", "PP-N4-v0": "PP $N=4$ (c)",
             "CN-N3-v0": "CN $N=3$ (d)", "TJ-N3-v0": "TJ $N=3$ (e)", "TJ-N4-v0": "TJ $N=4$ (f)"}
    for env in FIG3_ENVS:
        e = ends[ends["env"] == env]
        row = "| " + " | ".join([names[env]] + [cell(set(e[e["end"] >= steps]["label"])) for steps in (50_000, 100_000, 200_000, 300_000)]) + " |"
        assert row in text, f"book/experiments/fig3.md should list {env} as: {row}"


def test_the_reproduction_page_says_which_curves_are_still_rising(short_runs):
    """The bullet "Are the curves still rising?" quotes report.trend_table on the stored runs."""
    from is_core.report import trend_table

    t = trend_table(short_runs[short_runs["label"].isin(SIX)])
    text = (BOOK / "reproduction.md").read_text()
    bullet = next(line for line in text.splitlines() if line.startswith("- **Are the curves still rising?**"))
    for env, name in (("PP-N2-v0", "PP $N=2$"), ("PP-N3-v0", "PP $N=3$")):
        labels = list(AT_200K[env])
        t2 = trend_table(short_runs[short_runs["run"].isin(list(runs_200k(env).values()))], envs=[env]).set_index("scheme")
        assert (t2.loc[labels, "steps"] == 200_000).all() and (t2.loc[labels, "trend"] == "rising").all()
        halves = "the second halves of those runs" if len(labels) > 1 else "the second half of that run"
        assert (f"{name}'s {' and '.join(labels)}, stored at 200,000 steps too, rose by "
                f"{' and '.join(t2.loc[labels, 'gain'])} over {halves}") in bullet
        longer = list(AT_300K[env])  # their longest runs, continued to 300,000 steps
        if longer:
            t3 = t.set_index(["setting", "scheme"]).loc[env]
            assert (t3.loc[longer, "steps"] == 300_000).all() and (t3.loc[longer, "trend"] == "rising").all()
            assert (f"{name}'s {listed_names(longer)}, stored at 300,000 steps too, rose by "
                    f"{listed_names(list(t3.loc[longer, 'gain']))} over the second halves of those runs") in bullet
    # PP N=2 and N=3 read at 100,000 steps: each seed from its longest run, cut there (a 200,000-step run's first half)
    pp23 = short_runs["env"].isin(list(AT_200K))
    d23 = report.one_run_per_seed(short_runs[pp23])
    t = pd.concat([trend_table(d23[(d23["step"] <= 100_000) & d23["label"].isin(SIX)], envs=list(AT_200K)),
                   trend_table(short_runs[short_runs["label"].isin(SIX) & ~pp23])], ignore_index=True)
    d2 = d23[d23["env"] == "PP-N2-v0"]
    pp = t[t["setting"].isin(["PP-N2-v0", "PP-N3-v0"])]
    assert len(pp) == 12 and (pp["trend"] == "rising").all()
    names = {"PP-N2-v0": "PP $N=2$", "PP-N3-v0": "PP $N=3$"}
    assert (pp["steps"] == 100_000).all(), "every PP N=2 and N=3 curve is read at 100,000 steps"
    at100 = pp[pp["steps"] == 100_000]
    pp2, pp3 = at100[at100["setting"] == "PP-N2-v0"], at100[at100["setting"] == "PP-N3-v0"]
    assert pp2["scheme"].tolist() == list(SIX) and pp3["scheme"].tolist() == list(SIX)
    listed = " and ".join(f"{r.scheme} {r.gain}" for r in pp2.itertuples())
    listed3 = " and ".join(f"{r.scheme} {r.gain}" for r in pp3.itertuples())
    assert f"and those of PP $N=3$, read likewise, by {listed3}. " in bullet
    # the PP N=2 bullet: the smallest and the largest gain over the second half at 100,000 steps
    lo2, hi2 = pp2.loc[pp2["mean"].idxmin()], pp2.loc[pp2["mean"].idxmax()]
    assert (lo2["scheme"], hi2["scheme"], lo2["mean"] > 24) == ("DIAL", "MADDPG", True)
    d2 = d2[d2["step"] <= 100_000]
    tripled = report.final_per_seed(d2, "PP-N2-v0", "MADDPG").mean() / report.final_per_seed(
        d2[d2["step"] <= 50_000], "PP-N2-v0", "MADDPG").mean()
    assert 2.5 < tripled < 3.0, f"MADDPG on PP N=2 grew {tripled:.2f}x from 50,000 to 100,000 steps ('nearly tripled')"
    assert f"every scheme gained from {lo2['gain']} (DIAL) to {hi2['gain']} (MADDPG, which nearly tripled)" in text
    assert (f"PP $N=2$'s, read at 100,000 steps (each scheme from the first 100,000 steps of its longest run, on both panels), "
            f"rose by {listed} over their second half, ") in bullet
    tj = t[t["setting"].isin(["TJ-N3-v0", "TJ-N4-v0"])]
    assert len(tj) == 12 and (tj["trend"] == "flat or undecided").all()
    pp4 = t[t["setting"] == "PP-N4-v0"].set_index("scheme")
    assert pp4.index[pp4["trend"] == "rising"].tolist() == list(PP_N4_PAST_100K)
    assert (pp4.drop(index=list(PP_N4_PAST_100K))["steps"] == 100_000).all()
    assert (pp4.loc[list(PP_N4_PAST_100K), "steps"] == 300_000).all()
    at200 = trend_table(short_runs[short_runs["run"].isin([PP_N4_MADDPG_200K, PP_N4_IS_200K])], envs=["PP-N4-v0"]).set_index("scheme")
    past = PP_N4_PAST_100K
    assert (f"{listed_names(past)} are rising by this rule, read at 300,000 steps, the {WORDS[len(past)]} schemes stored past "
            f"100,000 steps there: " + listed_names([f"{lab} {pp4.loc[lab, 'gain']}" for lab in past])
            + f" over their second half (MADDPG and IS {at200.loc['MADDPG', 'gain']} and {at200.loc['IS', 'gain']} over the second halves "
            f"of their 200,000-step runs)") in bullet
    stored = short_runs[short_runs["run"].isin([PP_N4_IS_100K, PP_N4_MADDPG_100K])]
    replicate = trend_table(stored, envs=["PP-N4-v0"]).set_index("scheme")
    assert (f"(the stored 100,000-step replicates rose MADDPG {replicate.loc['MADDPG', 'gain']} and IS "
            f"{replicate.loc['IS', 'gain']} over their second half)") in bullet
    d4 = report.one_run_per_seed(short_runs[(short_runs["env"] == "PP-N4-v0") & short_runs["label"].isin(PP_N4_PAST_100K)])
    took_off = {lab: sorted(first_past_30(g.pivot(index="step", columns="seed", values="eval_return")).values())
                for lab, g in d4.groupby("label")}
    assert all(len(v) == 5 for v in took_off.values())
    others = [f"{lab}'s between {took_off[lab][0]:,} and {took_off[lab][-1]:,}" for lab in past if lab != "IS"]
    assert (f"every seed of IS having taken off between {took_off['IS'][0]:,} and {took_off['IS'][-1]:,} steps, "
            + listed_names(others) + " (the") in bullet
    assert pp4.loc["ATOC", "steps"] == 100_000 and f"ATOC gained {pp4.loc['ATOC', 'gain']} over its second half" in bullet
    # the CN N=3 bullet: MADDPG hardly moved after 50,000 steps, the four communication baselines kept rising
    cn = t[t["setting"] == "CN-N3-v0"].set_index("scheme")
    assert cn.loc[list(SIX), "trend"].tolist() == ["flat or undecided"] + ["rising"] * 4 + ["flat or undecided"]
    assert (f"{cn.loc['MADDPG', 'gain']} for MADDPG, {cn.loc['DIAL', 'gain']} for DIAL, {cn.loc['TarMAC', 'gain']} for TarMAC, "
            f"{cn.loc['Comm-OA', 'gain']} for Comm-OA, {cn.loc['ATOC', 'gain']} for ATOC; IS's {cn.loc['IS', 'gain']} is undecided") in text


def test_the_authors_code_page_quotes_the_parity_window_and_paper_maddpg():
    """book/authors_code.md's table "The curve": per source, each seed's mean test return, training
    return and Q over the comparison window, as parity.window_summary gives them; and the final
    performance of the paper preset's MADDPG and IS at 100,000 steps (3 seeds) with their difference."""
    from is_core import parity

    s = parity.window_summary(parity.curves_beside_authors(BOOK / "results"), parity.WINDOW)
    text = (BOOK / "authors_code.md").read_text()
    rows = {"authors": "the authors' code, seeds 0 and 1", "ours, authors preset": "ours, `authors` preset, seeds 0-2",
            "ours, paper preset": "ours, `paper` preset, seeds 0-2", "ours, MADDPG, paper preset": "ours, MADDPG, `paper` preset, seeds 0-2"}
    for source, name in rows.items():
        g = s[s["source"] == source].sort_values("seed")
        cells = [", ".join(f"{v:.2f}" for v in g["eval_return"]), ", ".join(f"{v:.2f}" for v in g["train_return"]),
                 ", ".join(f"{v:.1f}" for v in g["q_mean"])]
        assert f"| {name} | {' | '.join(cells)} |" in text, f"authors_code.md should have the row {name}: {cells}"
    runs = load_results(BOOK / "results", recipe="")
    d = runs[(runs["env"] == "PP-N2-v0") & runs["run"].str.endswith("__100000steps__seeds0-1-2")]
    assert sorted(d["label"].unique()) == ["IS", "MADDPG"]
    m, i = report.final_per_seed(d, "PP-N2-v0", "MADDPG"), report.final_per_seed(d, "PP-N2-v0", "IS")
    assert (f"it ends at {report.quote(m)} at 100,000 steps" in text and f"IS at {report.quote(i)}" in text
            and f"IS minus MADDPG is {report.quote_difference(i, m)}" in text)


def test_the_rerun_page_quotes_where_pp_n2_dial_parts_from_its_stored_run(short_runs):
    """PP N=2's DIAL retrained: seeds 0-2 repeat the stored 50,000-step run, seeds 3 and 4 part at
    the first evaluation after the updates start; the page quotes seed 3 there."""
    old, new = stored_and_retrained(short_runs, "PP-N2-v0", "DIAL")
    m = old.merge(new, on=["seed", "step"], suffixes=("", "_new"))
    cols = ("eval_return", "critic_loss", "q_mean", "actor_loss")
    same = {s: all((g[c].fillna(0) == g[c + "_new"].fillna(0)).all() for c in cols) for s, g in m.groupby("seed")}
    assert same == {0: True, 1: True, 2: True, 3: False, 4: False}
    r = m[(m["seed"] == 3) & (m["step"] == 12_500)].iloc[0]
    assert (m[(m["seed"] == 3) & (m["step"] == 10_000)][["q_mean", "eval_return"]].values
            == m[(m["seed"] == 3) & (m["step"] == 10_000)][["q_mean_new", "eval_return_new"]].values).all()
    text = (BOOK / "rerun.md").read_text()
    assert (f"seed 3 at 12,500 steps: mean $Q$ {r['q_mean_new']:.6f} against the stored {r['q_mean']:.6f}, "
            f"an evaluation return of {r['eval_return_new']:.1f} against {r['eval_return']:.1f}") in text


def test_the_fig3_cost_table_quotes_the_pp_n2_training_wall_times():
    """The cost table's note on PP N=2: the 100,000-step runs' first 50,000 steps (training wall
    time at 50,000 steps, as logged) against the stored 50,000-step runs' whole time."""
    from is_core.runs import load_metrics

    def wall(run):
        m = load_metrics(BOOK / "results" / run)
        return m.loc[m["step"] == 50_000, "wall_time_s"].iloc[0]

    new = [wall(f"PP-N2-v0__{s}__100000steps__seeds0-1-2-3-4__short") for s in ("is-H5", "maddpg")]
    old = [wall(f"PP-N2-v0__{s}__50000steps__seeds0-1-2-3-4__short") for s in ("is-H5", "maddpg")]
    text = (BOOK / "experiments" / "fig3.md").read_text()
    assert (f"took {new[0]:,.0f} s and {new[1]:,.0f} s of training wall time here against those runs' "
            f"{old[0]:,.0f} s and {old[1]:,.0f} s") in text


RETRAIN_CHECKS = BOOK / "retrain_checks"
LOGGED = ["eval_return", "train_return", "critic_loss", "actor_loss", "auxiliary_loss", "q_mean",
          "actor_grad_norm", "action_saturation", "pre_tanh_abs", "updates"]


def assert_repeats_stored(longer: str, shorter: str) -> None:
    """The stored run ``longer``, trained from the start, repeats every logged number of the stored run ``shorter``
    (same config and seeds, a shorter budget) over the steps ``shorter`` ran, every seed; only the clocks differ."""
    from is_core.runs import load_metrics

    old, new = load_metrics(BOOK / "results" / shorter), load_metrics(BOOK / "results" / longer)
    cols = [c for c in old.columns if c not in ("env_steps_per_s", "wall_time_s", "cpu_time_s")]
    assert new["step"].max() > old["step"].max()
    pd.testing.assert_frame_equal(new[new["step"] <= old["step"].max()][cols].reset_index(drop=True), old[cols].reset_index(drop=True))


#: `sweep fig3-pp-n2 --profile short-300k --dry-run` on 2026-12-25 (4.01 h in all): MADDPG from the start, the others
#: from their 200,000-step checkpoints
PP_N2_300K_PRICE_H = {"MADDPG": 1.10, "DIAL": 0.45, "TarMAC": 0.53, "Comm-OA": 0.36, "ATOC": 0.83, "IS": 0.75}


def test_the_reproduction_page_quotes_what_pp_n2s_300k_runs_cost_in_all():
    """The "Not yet stored" bullet: PP N=2's six 300,000-step runs' training wall and CPU time past the runs they continued
    (MADDPG's from the start), summed from their logs, against the dry run's total (4.01 h, its per-run prices summed to
    rounding)."""
    total = 4.01
    assert abs(sum(PP_N2_300K_PRICE_H.values()) - total) <= 0.01
    start = {lab: None if lab == "MADDPG" else 200_000 for lab in SIX}
    wall, cpu = (sum(sum(_logged_per_process("PP-N2-v0", 300_000, lab, start[lab], c)) for lab in SIX)
                 for c in ("wall_time_s", "cpu_time_s"))
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert (f"they logged {wall:,.0f} s of training wall time and {cpu:,.0f} s of CPU time, against the dry run's {total:.2f} h "
            f"({wall / 3600 / total:.2f}x and {cpu / 3600 / total:.2f}x;") in text
    # the performance page's reading of the continuations' CPU time against their prices
    ratio = {lab: sum(_logged_per_process("PP-N2-v0", 300_000, lab, start[lab], "cpu_time_s")) / 3600 / PP_N2_300K_PRICE_H[lab]
             for lab in SIX}
    cont = sorted((lab for lab in SIX if lab != "MADDPG"), key=ratio.get)
    perf = " ".join((BOOK / "performance.md").read_text().split())
    assert ("PP $N=2$'s five continuations from 200,000 to 300,000 steps on 2026-12-25 (one machine, each beside at least one other training "
            "job, with test runs at times) took " + listed_names([f"{lab} {ratio[lab]:.2f}x" for lab in cont])
            + f" of their prices in CPU time, and its MADDPG, trained from the start to 300,000 steps there, {ratio['MADDPG']:.2f}x: "
            f"within {max(abs(r - 1) for r in ratio.values()):.0%} either way, priced high for "
            f"{WORDS[sum(ratio[lab] < 1 for lab in cont)]} of the continuations and low for {WORDS[sum(ratio[lab] > 1 for lab in cont)]}") in perf


#: the dry runs the pages quote from 2026-12-25 on, as `sweep --dry-run --save-plan` wrote them
PLANS = BOOK / "plans"


def plan_prices(name: str) -> tuple[dict[str, float], float]:
    """A saved plan's price per scheme label (its runs' scheme part, FOLDER_SCHEME) and its total, as the pages quote
    them (two decimals)."""
    from is_core.sweep import load_plan

    df, meta = load_plan(PLANS / name)
    label = {v: k for k, v in FOLDER_SCHEME.items()}
    return {label[r.split("__")[1]]: round(h, 2) for r, h in zip(df["run"], df["cpu_hours"])}, float(meta["total_cpu_hours"])


def test_the_reproduction_page_says_what_pp_n3s_300k_runs_cost_from_the_start_until_they_land(short_runs):
    """The "Not yet stored" bullet, while PP N=3 has no 300,000-step run stored: each run's price from the start and
    their total, as the dry run on the fresh machine of 2026-12-25 saved them (it held none of the 200,000-step runs'
    checkpoints); once the six land, this sentence goes."""
    prices, total = plan_prices("2026-12-25-fig3-pp-n3-short-300k.csv")
    assert list(prices) == list(SIX) and abs(sum(prices.values()) - total) <= 0.01
    assert short_runs[short_runs["env"] == "PP-N3-v0"]["step"].max() == 200_000
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert ("the six must be trained again from the start, priced by that machine's `--dry-run` (saved in `book/plans`) at "
            f"{total:.2f} CPU hours (" + listed_names([f"{lab} {h:.2f} h" for lab, h in prices.items()]) + ")") in text


def test_the_reproduction_page_says_how_pp_n4s_atoc_is_trained_to_300k_and_what_its_seed_shards_cost():
    """The "Not yet stored" bullet: PP N=4's ATOC, too long for one session as one job, is trained to 300,000 steps as
    one-seed shards kept in runs/shards; each finished shard's logged cost against the dry run's price per shard
    (saved in book/plans). When the shards are merged and the run lands, this sentence and test are rewritten."""
    from is_core.runs import load_metrics

    shards = sorted(d for d in (BOOK.parent / "runs" / "shards").iterdir() if d.name.startswith("PP-N4-v0__atoc__300000steps__"))
    assert [d.name for d in shards] == ["PP-N4-v0__atoc__300000steps__seeds4__short"]
    price = plan_prices("2026-12-25-fig3-pp-n4-atoc-seed-shards-short-300k.csv")[0]["ATOC"]
    m = load_metrics(shards[0]).groupby("step")[["wall_time_s", "cpu_time_s"]].max().loc[300_000]
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert (f"its seeds are trained as one-seed shards (`--seeds`), each priced at {price:.2f} h by the dry run saved in "
            "`book/plans` (a shard is priced at the five stacked seeds' rate per seed, which is optimistic, {doc}`rerun`) and "
            f"kept in `runs/shards` as it finishes: seed 4's, trained on 2026-12-25, logged {m['wall_time_s']:,.0f} s of "
            f"training wall time and {m['cpu_time_s']:,.0f} s of CPU time ({m['cpu_time_s'] / 3600 / price:.2f}x its price), "
            "and the other four are not trained yet.") in text


@pytest.mark.parametrize("label", AT_300K["PP-N2-v0"])
def test_pp_n2s_300k_runs_repeat_their_200k_runs_and_the_cost_table_says_how_each_was_trained(label):
    """Each PP N=2 run stored at 300,000 steps repeats every logged number of the stored 200,000-step run over its first
    200,000 steps, all five seeds (MADDPG trained from the start, the others continued from their checkpoints), on an AVX2
    machine, and the fig3 cost table has its row, saying which it was and that it repeats."""
    import json

    run, stored = PP_N2_LONGEST[label], PP_N2_RUNS_200K[label]
    assert_repeats_stored(run, stored)
    text = (BOOK / "experiments" / "fig3.md").read_text()
    how = "from the start" if label == "MADDPG" else "continued from 200,000"
    budget = "300,000 steps" if label == "MADDPG" else "to 300,000 steps"
    row = next(line for line in text.splitlines() if line.startswith(f"| PP $N=2$, {budget} | {label} ("))
    assert f"| {label} ({how}, 2026-12-25" in row and "`short-300k`" in row
    assert f" | {PP_N2_300K_PRICE_H[label]:.2f} h | " in row  # the dry run's price, which the cost-table tests hold it to
    assert row.endswith("its first 200,000 steps repeat the stored 200,000-step run bit for bit, all five seeds |")
    assert json.loads((BOOK / "results" / run / "config.json").read_text())["machine"]["cpu_capability"] == "AVX2"


def _same_numbers(a, b) -> bool:
    m = a.merge(b, on=["seed", "step"], suffixes=("", "_b"))
    return len(m) == len(a) and all((m[c].fillna(0) == m[c + "_b"].fillna(0)).all() for c in LOGGED)


@pytest.mark.parametrize("folder, stored, repeats", [
    ("PP-N2-v0__dial__12500steps__seeds0-1-2-3-4__short__avx2", "PP-N2-v0__dial__50000steps__seeds0-1-2-3-4__short", True),
    ("PP-N4-v0__comm_oa__12500steps__seeds0-1-2-3-4__short__avx2", "PP-N4-v0__comm_oa__50000steps__seeds0-1-2-3-4__short", False),
])
def test_the_rerun_page_quotes_the_retrains_with_torchs_kernels_at_avx2(folder, stored, repeats):
    """book/rerun.md: with torch's kernels at AVX2 this machine repeats PP N=2's stored DIAL run bit
    for bit (all five seeds, every logged number of the first 12,500 steps), and does not repeat PP
    N=4's stored Comm-OA run, whose AVX2 retrain is bit for bit the AVX512 one. The check folders hold
    the stored run's config (but the length) and record AVX2; the page prints the command that made each."""
    import json

    from is_core.runs import load_metrics

    run = RETRAIN_CHECKS / folder
    record = json.loads((run / "config.json").read_text())
    assert record["machine"]["cpu_capability"] == "AVX2"
    ref = json.loads((BOOK / "results" / stored / "config.json").read_text())["config"]
    assert {k: v for k, v in record["config"].items() if record["config"][k] != ref.get(k)} == {"total_steps": 12_500}
    assert record["config"]["threads"] == 1  # the preset pins one thread: the thread count is not what differs
    mine = load_metrics(run)
    assert sorted(mine["seed"].unique()) == [0, 1, 2, 3, 4] and mine["step"].max() == 12_500
    old = load_metrics(BOOK / "results" / stored)
    assert _same_numbers(mine, old[old["step"] <= 12_500]) == repeats
    if not repeats:  # the AVX512 retrain of 100,000 steps, trained from the start on this machine
        new = load_metrics(BOOK / "results" / stored.replace("50000steps", "100000steps"))
        assert _same_numbers(mine, new[new["step"] <= 12_500])
    env, scheme = folder.split("__")[:2]
    text = " ".join((BOOK / "rerun.md").read_text().split())
    assert (f"python -m is_core train --preset short --env {env} --scheme {scheme} --seeds 0 1 2 3 4 --total-steps 12500 "
            f"--out book/retrain_checks/{folder}`") in text
    assert "it repeats all five seeds of the stored run bit for bit" in text


def test_the_beyond_the_paper_page_quotes_the_message_ablations_of_the_short_recipes_is_on_pp_n4_and_pp_n2():
    """book/beyond_the_paper.md: PP N=4's and PP N=2's IS at 300,000 steps replayed with each message ablation
    (5 evaluation episodes per seed, the computed reproduction page's), as is_core.analysis gives them: the intact return,
    each drop with its 95% interval, which intervals exclude zero, and the verdict the claim row gives (it holds on
    PP N=4 and is not shown on PP N=2, where zeroing's interval reaches below zero)."""
    from is_core import analysis
    from is_core.report import beyond_paper_table

    runs = [PP_N4_IS_300K, PP_N2_LONGEST["IS"]]
    ablation = analysis.ablation_summary(analysis.message_ablation(BOOK / "results", runs, 5))
    text = " ".join((BOOK / "beyond_the_paper.md").read_text().split())
    pp4 = ablation[ablation["env"] == "PP-N4-v0"].set_index("variant")
    assert pp4["significant"].to_dict() == {"zeroed": True, "shuffled": True, "delayed-1": False, "delayed-5": True, "true-step": True}
    r = {v: f"{x['drop']:.1f} ({x['low']:.1f} to {x['high']:.1f}" for v, x in pp4.iterrows()}
    assert f"intact return {pp4['intact'].iloc[0]:.1f}), whose every seed learned" in text
    assert (f"zeroing its messages costs {r['zeroed'].replace('(', '(interval ')}), most of its return; shuffling them between senders costs {r['shuffled']}), "
            f"delaying them five steps {r['delayed-5']}), one step {r['delayed-1']}, not distinguishable from zero), and sending the "
            f"message the attention module makes from the true step in place of the imagined trajectory {r['true-step']})") in text
    assert pp4.loc["zeroed", "drop"] > 0.5 * pp4.loc["zeroed", "intact"]  # "most of its return"
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert (f"the 300,000-step run loses {r['zeroed'].replace('(', '(interval ')}) of an intact {pp4['intact'].iloc[0]:.1f}") in repro
    pp2 = ablation[(ablation["env"] == "PP-N2-v0") & (ablation["variant"] == "zeroed")].iloc[0]
    assert pp2["low"] < 0 < pp2["drop"]
    assert (f"it is *not shown* for the `short` recipe's IS on PP $N=2$ at 300,000 steps (a drop of {pp2['drop']:.1f}, interval "
            f"{pp2['low']:.1f} to {pp2['high']:.1f}, from {pp2['intact']:.1f}), where it held at 200,000 steps") in text
    rows = beyond_paper_table(ablation).set_index("claim")["verdict"]
    assert rows.to_dict() == {f"IS's receivers use the messages on {e} (zeroing them costs return)": v
                              for e, v in (("PP-N4-v0", "holds"), ("PP-N2-v0", "not shown"))}


def test_the_beyond_the_paper_page_quotes_the_message_ablations_of_pp_n2s_300k_runs_and_the_authors_and_paper_presets(short_runs):
    """book/beyond_the_paper.md's PP N=2 bullets: the five communicating schemes' 300,000-step runs and IS's `authors` and
    `paper` preset runs at 100,000 steps, replayed with their messages zeroed and shuffled, 10 evaluation episodes per seed
    (the message ablation notebook's): zeroing costs DIAL, Comm-OA and ATOC return, TarMAC's and IS's drops are not told
    apart from zero; and the reading that none of the five is told apart from MADDPG there."""
    from is_core import analysis

    comm = [lab for lab in SIX if lab != "MADDPG"]
    presets = {"authors": "PP-N2-v0__is-H5__100000steps__seeds0-1-2__authors", "paper": "PP-N2-v0__is-H5__100000steps__seeds0-1-2"}
    a = analysis.ablation_summary(analysis.message_ablation(BOOK / "results", [PP_N2_LONGEST[x] for x in comm] + list(presets.values()), 10))
    a["scheme"] = a["label"].str.split(" (", regex=False).str[0] + a["label"].str.extract(r"\((\w+), ")[0].map(lambda r: "" if r == "short" else f"@{r}")
    a = a.set_index(["scheme", "variant"])
    text = " ".join((BOOK / "beyond_the_paper.md").read_text().split())

    def drop(k, v):
        x = a.loc[(k, v)]
        return f"{x['drop']:.1f} ({x['low']:.1f} to {x['high']:.1f})"

    def of(k):
        return f"of {a.loc[(k, 'zeroed'), 'intact']:.1f}"

    z = a.xs("zeroed", level="variant")
    assert z.loc[comm, "low"].gt(0).to_dict() == {"DIAL": True, "TarMAC": False, "Comm-OA": True, "ATOC": True, "IS": False}
    assert z.loc[comm, "drop"].idxmin() == "IS"
    assert (f"zeroing the messages costs DIAL {drop('DIAL', 'zeroed').replace('(', '(interval ')} {of('DIAL').replace('of ', 'of an intact ')}, "
            f"Comm-OA {drop('Comm-OA', 'zeroed')} {of('Comm-OA')} and ATOC {drop('ATOC', 'zeroed')} {of('ATOC')}, while TarMAC's drop, "
            f"{drop('TarMAC', 'zeroed')} {of('TarMAC')}, and IS's, {drop('IS', 'zeroed')} {of('IS')}, the least of the five, are not told "
            f"apart from zero;") in text
    assert (f"shuffling them between senders costs DIAL {drop('DIAL', 'shuffled')}, Comm-OA {drop('Comm-OA', 'shuffled')}, "
            f"ATOC {drop('ATOC', 'shuffled')} and IS {drop('IS', 'shuffled')}, and TarMAC exactly nothing") in text
    assert a.loc[[(k, "shuffled") for k in ("DIAL", "Comm-OA", "ATOC", "IS")], "low"].gt(0).all()
    assert (a.loc[("TarMAC", "shuffled"), ["drop", "low", "high"]] == 0).all()
    assert a.loc[("IS", "shuffled"), "drop"] > a.loc[("IS", "zeroed"), "drop"]  # "lose less to silence than to messages from the wrong sender"
    assert ("at both budgets IS's policies lose less to silence than to messages from the wrong sender, and at 300,000 steps their "
            "loss to silence is no longer told apart from zero.") in text
    assert {report.final_pair(short_runs, "PP-N2-v0", k, "MADDPG")[2] for k in comm} == {300_000}
    diffs = [report.difference_ci(*report.final_pair(short_runs, "PP-N2-v0", k, "MADDPG")[:2]) for k in comm]
    assert all(lo < 0 < hi for _, lo, hi in diffs) and "None of the five is told apart from MADDPG, which sends no messages, at 300,000 steps" in text
    for p, (intact, zl, zh) in {"authors": ("10.1", "0.6", "10.8"), "paper": ("6.0", "-2.0", "3.0")}.items():
        x = a.loc[(f"IS@{p}", "zeroed")]
        assert (f"{x['intact']:.1f}", f"{x['low']:.1f}", f"{x['high']:.1f}") == (intact, zl, zh)
    assert f"(3 seeds, intact return 10.1): zeroing the messages costs {drop('IS@authors', 'zeroed').replace('(', '(95% interval ')}." in text
    assert f"(intact 6.0): no ablation's drop is distinguishable from zero (zeroed: {drop('IS@paper', 'zeroed').replace(' (', ', interval ').rstrip(')')})" in text
    assert not a.xs("IS@paper", level="scheme")["significant"].any()


def test_the_beyond_the_paper_page_quotes_the_short_recipes_imagination_as_the_stored_is_runs_give_it():
    """book/beyond_the_paper.md: the imagination accuracy and attention of the short recipe's IS runs
    whose weights are stored (the imagination notebook's own functions, 10 episodes per seed)."""
    from is_core import analysis

    runs = {"PP N=2": PP_N2_LONGEST["IS"],
            "PP N=3": TABLE1_IS["PP-N3-v0"], "PO": TABLE1_IS["PP-N3-PO-v0"]}
    assert set(runs.values()) <= set(analysis.stored_runs(BOOK / "results", ["PP-N2-v0", "PP-N3-v0", "PP-N3-PO-v0"], ("is",)))
    acc, att = analysis.imagination_study(BOOK / "results", list(runs.values()), 10)
    s = analysis.accuracy_summary(acc)
    assert (s["high"] < 1).all(), "every interval below 1"
    text = " ".join((BOOK / "beyond_the_paper.md").read_text().split())

    def span(run, q):
        r = s[(s["run"] == run) & (s["quantity"] == q)]["ratio"]
        return f"{r.min():.2f} to {r.max():.2f}"

    obs = [span(runs[k], "observation") for k in runs]
    act = [span(runs[k], "action") for k in runs]
    assert (f"the observation's ratio is {obs[0]} on PP $N=2$, {obs[1]} on PP $N=3$ and {obs[2]} partially observable, "
            f"the action's {act[0]}, {act[1]} and {act[2]}") in text
    steps = analysis.steps_table(acc, att)
    assert f"({steps['attention'].min():.3f} to {steps['attention'].max():.3f} on every step, against" in text
    # "falls with the step on all three"
    assert all(steps[steps["run"] == r].sort_values("k")["attention"].is_monotonic_decreasing for r in runs.values())
    check = analysis.reading_check(steps).set_index("run")
    n2, n3, po = (check.loc[runs[k]] for k in runs)
    assert [c["most_attended_k"] for c in (n2, n3, po)] == [0, 0, 0] and not check["reading_holds"].any()
    # the farthest step the least attended and the worst predicted on each
    for r in runs.values():
        one = steps[steps["run"] == r].set_index("k")
        assert one["attention"].idxmin() == 4 and one["observation_ratio"].idxmax() == 4, r
    far = [f"{check.loc[runs[k], 'farthest_attention']:.3f}" for k in runs]
    assert [c["best_predicted_k"] for c in (n2, n3, po)] == [1, 1, 1]
    assert (f"the most attended step is $k=0$ on all three, the farthest, $k=4$, the least attended ({far[0]}, {far[1]} and "
            f"{far[2]} of weight) and the worst predicted, and the best predicted is $k=1$ on all three") in text


def test_the_aggregate_bullet_says_where_is_minus_maddpg_excludes_zero(short_runs):
    """The aggregate bullet's reading: IS minus MADDPG excludes zero on PP N=3 at 50,000, 100,000 and 200,000
    steps, and on PP N=2 at 50,000 steps only (not at 100,000 or 200,000)."""
    from scipy import stats

    def low(env, steps):
        d = report.one_run_per_seed(short_runs[short_runs["env"] == env])
        a, b, bud = report.final_pair(d[d["step"] <= steps], env, "IS", "MADDPG")
        assert bud == steps
        r = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
        return r.low

    assert low("PP-N3-v0", 50_000) > 0 and low("PP-N3-v0", 100_000) > 0 and low("PP-N3-v0", 200_000) > 0
    assert low("PP-N2-v0", 50_000) > 0 and low("PP-N2-v0", 100_000) < 0 and low("PP-N2-v0", 200_000) < 0
    text = (BOOK / "reproduction.md").read_text()
    assert ("on PP $N=3$, where IS minus MADDPG excludes zero at 50,000, 100,000 and 200,000 steps "
            "(on PP $N=2$ it did at 50,000 steps only)") in text
    # and across settings the probability's interval contains 0.5, which the bullet says
    from is_core.aggregate import aggregate_view
    from is_core.train import reference_returns

    _, imp, _ = aggregate_view(short_runs, SIX, {e: reference_returns(e) for e in short_runs["env"].unique()})
    r = imp[imp["baseline"] == "MADDPG"].iloc[0]
    assert r.low < 0.5 < r.high, "the bullet says the interval over MADDPG contains 0.5"
    assert (f"across settings IS is not told apart from MADDPG by this measure ({r.probability:.2f} "
            f"[{r.low:.2f}, {r.high:.2f}])") in text
    assert ((imp["low"] < 0.5) & (0.5 < imp["high"])).all() and "none of the five intervals excludes 0.5" in text
    # TJ N=3's share, which the bullet quotes, and the trend gains it compares
    from is_core.aggregate import probability_of_improvement, score_matrices
    from is_core.report import trend_table

    scores, envs = score_matrices(short_runs, SIX, {e: reference_returns(e) for e in short_runs["env"].unique()})
    k = envs.index("TJ-N3-v0")
    p3 = probability_of_improvement(scores["IS"][:, [k]], scores["MADDPG"][:, [k]])
    tj = trend_table(short_runs[short_runs["label"].isin(["MADDPG", "IS"])], envs=["TJ-N3-v0"]).set_index("scheme")
    assert (tj["steps"] == 100_000).all() and (tj["trend"] == "flat or undecided").all()
    assert (f"where IS's curves rose more over their second half than MADDPG's ({tj.loc['IS', 'gain'].split()[0]} against "
            f"{tj.loc['MADDPG', 'gain'].split()[0]}, neither told apart from zero) and a run of IS beats one of MADDPG in {p3:.0%} of the pairs") in text



def _cost_rows(cells: int = 3):
    """The Fig. 3 cost table's rows: their first ``cells`` cells (setting, runs, job time, dry run, ratio)."""
    text = (BOOK / "experiments" / "fig3.md").read_text()
    table = text.split("### What the runs cost", 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip("|").split(" | ")] for line in table.splitlines()
            if line.startswith("| ") and not line.startswith(("| setting", "| ---"))]
    assert len(rows) >= 10
    return [(r + [""] * cells)[:cells] for r in rows]


def _cost_row_runs(setting: str, runs: str):
    """A cost row's setting, budget, labels and the step its runs were continued from (None: from the start)."""
    m = re.fullmatch(r"(PP|CN|TJ) \$N=(\d)\$, (?:to )?([\d,]+) steps", setting)
    assert m, setting
    names = runs.split(" (")[0]
    labels = list(SIX) if names == "all six" else names.split(", ")
    start = 50_000 if "continued from 50,000" in runs else 200_000 if "continued from 200,000" in runs else None
    return f"{m[1]}-N{m[2]}-v0", int(m[3].replace(",", "")), labels, start


def _logged_per_process(env: str, steps: int, label: str, start, column: str) -> list[float]:
    """A stored run's logged ``column`` (``wall_time_s`` or ``cpu_time_s``) at its last step, less that at the step it
    was continued from: one value, or one per seed shard it was merged from."""
    from is_core.runs import load_metrics
    from is_core.shards import shard_seeds

    run = BOOK / "results" / f"{env}__{FOLDER_SCHEME[label]}__{steps}steps__seeds0-1-2-3-4__short"
    metrics = load_metrics(run)
    out = []
    for part in shard_seeds(run):
        m = metrics[metrics["seed"] == min(part)].set_index("step")[column]
        assert m.index.max() == steps
        out.append(m[steps] - (m[start] if start else 0.0))
    return out


@pytest.mark.parametrize("setting, runs, job, dry, ratio", _cost_rows(5))
def test_the_fig3_cost_tables_ratios_and_cpu_times_are_the_runs_own(setting, runs, job, dry, ratio):
    """The cost table's last two cells: each leading ratio is its job time over its dry-run price (one per run, or one
    per price where a row gives two, the second with the clock factor), and each quoted CPU time is the one its run
    logged (per process, less the part it was continued from), its ratio over the price as quoted."""
    env, steps, labels, start = _cost_row_runs(setting, runs)
    prices = [float(h) for h in re.findall(r"(\d+\.\d+) h", dry)]
    head = re.match(r"((?:\d+\.\d+x(?:, | and |; )?)+)", ratio)
    if job.endswith(" h in all") or not prices:
        return
    seconds = [int(x.replace(",", "")) for x in re.findall(r"([\d,]+) s", job)]
    if head:
        quoted = re.findall(r"\d+\.\d+(?=x)", head[1])
        want = ([j / p for j, p in zip(seconds, prices)] if len(seconds) == len(prices)
                else [seconds[0] / p for p in prices] if len(seconds) == 1 else None)
        assert want is not None and len(quoted) == len(want), (setting, runs[:30], quoted, seconds, prices)
        for q, w in zip(quoted, want):
            digits = len(q.split(".")[1])
            assert float(q) == round(w / 3600, digits), (setting, runs[:30], q, w / 3600)
    cpu = re.search(r"([\d,]+) s(?: and ([\d,]+) s)? of CPU time(?:, what the dry run prices)?: (\d+\.\d+)x(?: and (\d+\.\d+)x)?", ratio)
    if not cpu:
        return
    quoted_cpu = [int(c.replace(",", "")) for c in cpu.group(1, 2) if c]
    quoted_ratio = [r for r in cpu.group(3, 4) if r]
    logged = [c for lab in labels for c in _logged_per_process(env, steps, lab, start, "cpu_time_s")]
    assert len(quoted_cpu) == len(logged) == len(quoted_ratio), (setting, runs[:30])
    for q, c, r, p in zip(quoted_cpu, logged, quoted_ratio, prices if len(prices) == len(logged) else prices[-1:] * len(logged)):
        assert q == round(c), (setting, runs[:30], q, c)
        assert float(r) == round(q / 3600 / p, 2), (setting, runs[:30], r, q / 3600 / p)


@pytest.mark.parametrize("setting, runs, job", _cost_rows())
def test_the_fig3_cost_tables_job_times_are_the_runs_own_training_wall_times(setting, runs, job):
    """Each job time of the cost table (taken from the sweep's log) is its run's training wall time
    as the run folder logged it (``wall_time_s`` at the last step, less that at the step it was
    continued from), plus the process's start and last save: between 1.000x and 1.025x. A row of
    "x.x h in all" is the sum of its runs' wall times, to one decimal of an hour."""
    env, steps, labels, start = _cost_row_runs(setting, runs)

    def walls(label):
        """The run's training wall time per process: one, or one per seed shard it was merged from."""
        return _logged_per_process(env, steps, label, start, "wall_time_s")

    if job.endswith(" h in all"):
        assert float(job.split()[0]) == round(sum(sum(walls(lab)) for lab in labels) / 3600, 1)
        return
    logged = [w for lab in labels for w in walls(lab)]  # a run merged from shards: one job time per shard
    if job.endswith(" s logged"):  # a job in two parts (stopped and resumed): the training wall time its run logged
        assert len(logged) == 1 and int(job.split()[0].replace(",", "")) == round(logged[0]), (labels, job, logged)
        return
    seconds = [int(s.removesuffix(" s").replace(",", "")) for s in job.split(", ")]
    assert len(seconds) == len(logged)
    for quoted, w in zip(seconds, logged):
        assert 1.0 <= quoted / w <= 1.025, (labels, quoted, w)


def test_the_rerun_page_quotes_pp_n4_comm_oa_retrained_with_the_stored_runs_own_commit():
    """book/rerun.md: PP N=4's Comm-OA retrained on this machine with the commit that trained the
    stored run repeats today's code bit for bit (the AVX2 check and the 100,000-step run's first
    12,500 steps) and not the stored run: the code is not what makes the stored run differ."""
    import json

    from is_core.runs import load_metrics

    folder = "PP-N4-v0__comm_oa__12500steps__seeds0-1-2-3-4__short__at-8cd22be"
    stored = "PP-N4-v0__comm_oa__50000steps__seeds0-1-2-3-4__short"
    record = json.loads((RETRAIN_CHECKS / folder / "config.json").read_text())
    ref = json.loads((BOOK / "results" / stored / "config.json").read_text())
    assert record["git_commit"] == ref["git_commit"] and record["git_commit"].startswith("8cd22be")
    assert record["versions"] == ref["versions"]
    assert {k: v for k, v in record["config"].items() if v != ref["config"].get(k)} == {"total_steps": 12_500}
    mine = load_metrics(RETRAIN_CHECKS / folder)
    assert sorted(mine["seed"].unique()) == [0, 1, 2, 3, 4] and mine["step"].max() == 12_500
    old = load_metrics(BOOK / "results" / stored)
    new = load_metrics(BOOK / "results" / stored.replace("50000steps", "100000steps"))
    today = load_metrics(RETRAIN_CHECKS / "PP-N4-v0__comm_oa__12500steps__seeds0-1-2-3-4__short__avx2")
    assert not _same_numbers(mine, old[old["step"] <= 12_500])
    assert _same_numbers(mine, new[new["step"] <= 12_500]) and _same_numbers(mine, today)
    text = " ".join((BOOK / "rerun.md").read_text().split())
    assert (f"`git worktree add ../at-8cd22be 8cd22be`, then in it `PYTHONPATH=. python -m is_core train --preset short "
            f"--env PP-N4-v0 --scheme comm_oa --seeds 0 1 2 3 4 --total-steps 12500 --out book/retrain_checks/{folder}`") in text
    assert "For PP $N=4$ the code is not the cause either, and that is measured" in text


def test_the_reproduction_pages_opening_names_every_run_stored_at_200k(short_runs):
    """The opening list of book/reproduction.md names the runs stored at 200,000 steps: a run landed there without the
    list being rewritten fails here."""
    ends = short_runs.groupby(["run", "env", "label"])["step"].max().reset_index()
    at200 = {(r.env, r.label) for r in ends[ends["step"] == 200_000].itertuples()}
    assert at200 == ({("PP-N2-v0", lab) for lab in SIX} | {("PP-N3-v0", lab) for lab in SIX} | {("PP-N2-v0", "MADDPG-p"), ("PP-N3-v0", "MADDPG-p")}
                     | {("PP-N4-v0", lab) for lab in PP_N4_200K} | {("PP-N3-PO-v0", lab) for lab in ("MADDPG", "IS")})
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert ("at 200,000 steps (`short-200k`, trained from the start) all six schemes of PP $N=2$ and of PP $N=3$, Fig. 6's MADDPG-p "
            "on PP $N=2$ and on PP $N=3$, MADDPG and IS on PP $N=4$ and Table 1's IS and MADDPG partially observable") in text


def test_the_reproduction_pages_opening_names_every_run_stored_at_300k(short_runs):
    """The opening list of book/reproduction.md names the runs of Fig. 3's schemes stored at 300,000 steps (PP N=4's
    five and PP N=2's six), and how each was trained: a run landed there without the list being rewritten fails here."""
    ends = short_runs[short_runs["label"].isin(SIX)].groupby(["run", "env", "label"])["step"].max().reset_index()
    at300 = {(r.env, r.label) for r in ends[ends["step"] == 300_000].itertuples()}
    assert at300 == {("PP-N4-v0", lab) for lab in PP_N4_PAST_100K} | {("PP-N2-v0", lab) for lab in AT_300K["PP-N2-v0"]}
    assert AT_300K["PP-N2-v0"] == SIX
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    fig6 = short_runs[short_runs["label"] == "MADDPG-p"].groupby(["env", "label"])["step"].max()
    assert set(fig6[fig6 == 300_000].index) == {(e, lab) for e in FIG6_300K for lab in FIG6_300K[e]}
    assert ("at 300,000 steps (`short-300k`) MADDPG and IS on PP $N=4$, continued, and DIAL, TarMAC and Comm-OA there, trained "
            "from the start, all six schemes of PP $N=2$, MADDPG trained from the start and the other five continued from "
            "their 200,000-step runs, and Fig. 6's MADDPG-p on PP $N=2$, trained from the start)") in text
    rerun = " ".join((BOOK / "rerun.md").read_text().split())  # and the rerun page says they repeat (the per-run test checks it)
    assert ("Their 300,000-step runs of 2026-12-25, on this project's AVX2 machine, repeat the stored 200,000-step runs' every "
            "logged number over their first 200,000 steps, all five seeds of all six") in rerun


def test_the_reproduction_page_quotes_the_seeds_that_would_decide(short_runs):
    """The "Seeds that would decide" bullet: report.seeds_to_decide on each quoted comparison at the budget both of its
    schemes reached (PP N=3's at 200,000 steps, PP N=2's at 300,000, with PP N=2's at 200,000 beside them), and its
    reading (the claim 7 and claim 6 comparisons it names need hundreds of seeds, far past any budget here)."""
    n = {(env, a, b): report.seeds_to_decide(*report.final_pair(short_runs, env, a, b)[:2])
         for env, pairs in {"PP-N3-v0": [("IS", x) for x in ("TarMAC", "DIAL", "Comm-OA", "ATOC")]
                            + [(x, "MADDPG") for x in ("TarMAC", "DIAL", "Comm-OA", "ATOC", "IS")]
                            + [("IS", "MADDPG-p")],
                            "PP-N2-v0": [("IS", x) for x in ("MADDPG-p", "ATOC", "DIAL", "TarMAC", "Comm-OA", "MADDPG")]}.items()
         for a, b in pairs}
    assert {(env, a, b): report.final_pair(short_runs, env, a, b)[2] for env, a, b in n} == {
        k: 300_000 if k[0] == "PP-N2-v0" else 200_000 for k in n}
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    p3, p2 = (lambda *k: n[("PP-N3-v0", *k)]), (lambda *k: n[("PP-N2-v0", *k)])
    seeds = lambda k: "more than 1,000" if k is None else f"{k:,}"  # noqa: E731 (past report.seeds_to_decide's 1,000)
    at200 = {b: report.seeds_to_decide(*report.final_pair(upto(short_runs, 200_000), "PP-N2-v0", "IS", b)[:2])
             for b in ("MADDPG-p", "ATOC", "DIAL", "TarMAC", "Comm-OA", "MADDPG")}
    side = ("on the paper's side" if report.difference_ci(*report.final_pair(short_runs, "PP-N2-v0", "IS", "MADDPG-p")[:2])[0] > 0
            else "on the side opposite the paper's")
    assert (f"on PP $N=3$ at 200,000 steps, for IS minus TarMAC {p3('IS', 'TarMAC')}, minus DIAL {p3('IS', 'DIAL')}, minus Comm-OA "
            f"{p3('IS', 'Comm-OA')} and minus ATOC {p3('IS', 'ATOC')} (claim 7), and for TarMAC, DIAL and Comm-OA minus MADDPG "
            f"{p3('TarMAC', 'MADDPG')}, {p3('DIAL', 'MADDPG')} and {p3('Comm-OA', 'MADDPG')} (claims 3, 2 and 1's part there; ATOC and "
            f"IS minus MADDPG, whose intervals exclude zero with 5, give {p3('ATOC', 'MADDPG')} and {p3('IS', 'MADDPG')}), and for IS minus MADDPG-p "
            f"{p3('IS', 'MADDPG-p')} (claim 22); on PP $N=2$ at 300,000 steps, for IS minus MADDPG-p {seeds(p2('IS', 'MADDPG-p'))} "
            f"(claim 21, {side}), minus ATOC {seeds(p2('IS', 'ATOC'))}, minus DIAL {seeds(p2('IS', 'DIAL'))}, minus TarMAC "
            f"{seeds(p2('IS', 'TarMAC'))}, minus Comm-OA {seeds(p2('IS', 'Comm-OA'))} and minus MADDPG {seeds(p2('IS', 'MADDPG'))} "
            f"(at 200,000 steps these were " + ", ".join(seeds(at200[b]) for b in ("MADDPG-p", "ATOC", "DIAL", "TarMAC", "Comm-OA"))
            + f" and {seeds(at200['MADDPG'])}).") in text
    assert p2("IS", "MADDPG") is None and p2("IS", "MADDPG-p") is None  # past report.seeds_to_decide's 1,000
    assert min(p3("IS", "ATOC"), p3("IS", "Comm-OA"), p2("IS", "DIAL")) > 100
    means = {lab: report.final_per_seed(short_runs, "PP-N2-v0", lab).mean() for lab in ("IS", "ATOC", "MADDPG-p")}
    above = [lab for lab in ("ATOC", "MADDPG-p") if means[lab] > means["IS"]]
    assert above == ["ATOC", "MADDPG-p"]  # both 300,000-step means above IS's
    assert report.difference_ci(*report.final_pair(short_runs, "PP-N2-v0", "IS", "MADDPG-p")[:2])[0] < 0
    assert f"(and on PP $N=2$ its mean is below {listed_names([lab + chr(39) + 's' for lab in above])} at 300,000 steps)" in text


def test_the_intro_pages_summary_counts_the_verdicts_as_the_reproduction_notebook_makes_them(short_runs):
    """book/intro.md's "What reproduces here": the claims' verdicts and their parts', from report.claim_checks and
    report.verdict_table on the short recipe's stored runs with the notebook's arguments (5 episodes for the weights)."""
    from is_core.experiments import table1_weights
    from is_core.report import claim_checks, verdict_table
    from is_core.train import reference_returns

    pp3 = short_runs[short_runs["env"].isin(["PP-N3-v0", "PP-N3-PO-v0"])]
    args = dict(attention=table1_weights(BOOK / "results", pp3, 5), last=3,
                references={e: reference_returns(e) for e in short_runs["env"].unique()})
    claims = {c["#"]: c["verdict"] for c in claim_checks(short_runs, **args)}
    assert len(claims) == 22 and claims[20] == "reproduced" and claims[19] == "not reproduced"
    assert {k: v for k, v in claims.items() if k not in (12, 13, 19, 20)} == {k: "inconclusive" for k in claims if k not in (12, 13, 19, 20)}
    parts = verdict_table(short_runs, **args)
    parts = parts[~parts["#"].isin([19, 20])]
    verdict = parts["effect"].str.extract(r"\((.*)\)$")[0]
    assert len(parts) == 72 and (verdict == "reproduced").sum() == 5 and (verdict == "not reproduced").sum() == 0
    shown = parts[verdict == "reproduced"]
    assert sorted(zip(shown["setting"], shown["comparison"])) == [
        ("CN-N3-v0", "Comm-OA minus MADDPG"), ("PP-N3-v0", "ATOC minus MADDPG"), ("PP-N3-v0", "IS minus MADDPG"),
        ("TJ-N3-v0", "IS (H=3) minus MADDPG"), ("TJ-N4-v0", "Comm-OA minus MADDPG")]
    text = " ".join((BOOK / "intro.md").read_text().split())
    assert ("Of the paper's 22 claims in that page's numbering, two are *reproduced*: with partial observation the current and the "
            "next imagined steps get the most attention (claim 20, narrowly), and the imagined trajectories predict") in text
    assert "(claim 12, judged by measurement on the Fig. 5 page); one is *not reproduced*" in text  # its test: the fig5 one
    assert "and the other 18 are *inconclusive*. Of the 72 comparisons those 18 are made of, 5 are *reproduced*" in text
    assert "and none is contradicted: the other 67 have 95% intervals that contain zero" in text


def test_the_fig5_page_judges_claims_12_and_13_on_the_run_it_draws():
    """fig5.md's verdicts, on the IS run the fig5 notebook draws under the book profile (TABLE1_STEPS): claim 13 by
    is_core.analysis.prey_attention over 10 evaluation episodes per seed, as the notebook measures it (the rule's
    interval contains zero: inconclusive), claim 12's two measured readings by is_core.analysis.others_prediction on
    the same episodes (the others' positions beat standing still at every step; the mismatch falls over the episode,
    more than the agents' own motion does)."""
    from is_core import analysis
    from is_core.experiments import mean_ci95
    from is_core.train import evaluate, load_learner

    run = BOOK / "results" / TABLE1_IS["PP-N3-v0"]
    learner, cfg = load_learner(run)
    reach = analysis.prey_attention(evaluate(learner, cfg.env, cfg.seeds, 10, cfg.eval_seed, record=True), cfg.env)
    (hm, hl, hh), (xm, xl, xh) = mean_ci95((reach["hit"] - reach["chance"]).tolist()), mean_ci95(reach["excess"].tolist())
    assert hl < 0 < hh and xl < 0 < xh  # inconclusive, and no excess weight either
    text = " ".join((BOOK / "experiments" / "fig5.md").read_text().split())
    assert (f"On the 200,000-step run {reach['share'].mean():.1%} of the agent-steps reach a prey within the horizon (the nine prey are "
            f"dense), and their most attended step is $k^*$ in {reach['hit'].mean():.3f} of them against chance's "
            f"{reach['chance'].mean():.3f}: a difference of {hm:+.3f} [{hl:.3f}, {hh:.3f}], so claim 13 is *inconclusive*") in text
    assert f"by {xm:+.4f} [{xl:.4f}, {xh:.4f}], nothing beside weights that span" in text
    acc, att = analysis.imagination_study(BOOK / "results", [run.name], 10)
    obs = analysis.accuracy_summary(acc).query("quantity == 'observation'")
    assert (obs["high"] < 1).all() and f"(ratios {obs['ratio'].min():.2f} to {obs['ratio'].max():.2f}, {{doc}}`../beyond_the_paper`)" in text
    # claim 12's two measured readings: the other agents' positions, and the mismatch over the episode
    record = evaluate(learner, cfg.env, cfg.seeds, 10, cfg.eval_seed, record=True)
    others = analysis.others_prediction(record, learner.ctx.n_agents)
    ratio = [mean_ci95(g["ratio"].tolist()) for _, g in others.groupby("k")]
    assert all(hi < 1 for _, _, hi in ratio)
    assert (f"(error ratios {min(m for m, _, _ in ratio):.2f} to {max(m for m, _, _ in ratio):.2f}, every interval below 1), so "
            "\"agents roughly predict the others' future\" is *reproduced*") in text
    per_seed = others.groupby("seed")[["early", "late", "early_standstill", "late_standstill"]].mean()
    dm, dl, dh = mean_ci95((per_seed["early"] - per_seed["late"]).tolist())
    assert dl > 0 and (per_seed["early"] - per_seed["late"]).mean() > (per_seed["early_standstill"] - per_seed["late_standstill"]).mean()
    assert (f"from {per_seed['early'].mean():.3f} over the first 10 steps to {per_seed['late'].mean():.3f} over the last 10, a fall of "
            f"{dm:+.3f} [{dl:.3f}, {dh:.3f}] (an interval above zero: *reproduced*), more than the agents' own motion falls over the "
            f"same steps (standing still's error {per_seed['early_standstill'].mean():.3f} and {per_seed['late_standstill'].mean():.3f})") in text
    steps = analysis.steps_table(acc, att)
    assert f"weights that span {steps['attention'].min():.3f} to {steps['attention'].max():.3f}" in text
    # and its third: the received messages move the plans
    plan = analysis.message_plan_shift(learner, cfg.env, cfg.seeds, 10, cfg.eval_seed)
    ps = plan.groupby("seed")[["shift", "reach"]].mean()
    (sm, sl, sh), (rm, rl, rh) = mean_ci95(ps["shift"].tolist()), mean_ci95((ps["shift"] / ps["reach"]).tolist())
    by_k = plan.groupby("k")["shift"].mean()
    assert sl > 0 and by_k[1] == 0 and by_k.is_monotonic_increasing and 0.5 < by_k.iloc[-1] / 0.125 < 0.75  # "about two thirds"
    assert (f"an agent's own imagined positions move by {sm:.3f} [{sl:.3f}, {sh:.3f}] on average, {rm:.1%} [{rl:.1%}, {rh:.1%}] of how "
            f"far its plan goes (nothing at the first imagined step, whose action is the one taken; {by_k.iloc[-1]:.3f} at the farthest") in text
    assert "So claim 12 is *reproduced* in these three measurable readings" in text
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert "claim 13 (attention highest at the imagined step that reaches a prey) is *inconclusive* there" in repro
    assert "and claim 12 *reproduced* in its three measurable readings" in repro


def test_the_fig6_pages_third_figure_draws_each_scheme_at_its_longest_stored_run():
    """fig6.md's sentence on the third figure: the book profile's fig6 notebook reads each scheme from its longest
    stored run up to short-300k, which gives all three schemes of PP N=2 at 300,000 steps and of PP N=3 at 200,000."""
    from is_core.book import PROFILES
    from is_core.sweep import stored_at_longest

    p = PROFILES["book"]["fig6"]
    profiles = list(dict.fromkeys(x for x in (p["profile"], p["longer_profile"], *p["between_profiles"], p["longest_profile"]) if x))
    longest, _, _ = stored_at_longest(p["longest_experiments"], profiles, BOOK / "results", schemes=p["schemes"])
    ends = longest.groupby(["env", "label"])["step"].max().to_dict()
    assert ends == {(e, lab): s for e, s in (("PP-N2-v0", 300_000), ("PP-N3-v0", 200_000)) for lab in ("MADDPG", "MADDPG-p", "IS")}
    assert p["longer_profile"] == "short-100k"  # the second figure stays at 100,000 steps, so the book shows both
    text = " ".join((BOOK / "experiments" / "fig6.md").read_text().split())
    assert "up to `short-300k`, so all three schemes of PP $N=2$ at 300,000 steps and of PP $N=3$ at 200,000)" in text
    assert ("the third figure draws PP $N=2$'s panel at 300,000 steps and PP $N=3$'s at 200,000, while the second stays at "
            "100,000 steps (`longer_profile` `short-100k`)") in text


def test_the_fig6_pages_quote_pp_n2s_200k_maddpg_p_run(short_runs):
    """fig6.md and the reproduction page at 200,000 steps on PP N=2: MADDPG-p the highest mean of the seven schemes,
    the three of Fig. 6 still rising, IS minus MADDPG-p containing zero (claim 21 inconclusive, its point estimate
    below zero), MADDPG-p's lead over MADDPG no longer above zero; the run's seeds and logged cost."""
    from is_core.runs import load_metrics

    run = "PP-N2-v0__maddpg_p-H5__200000steps__seeds0-1-2-3-4__short"
    labels = SIX + ("MADDPG-p",)
    short_runs = upto(short_runs, 200_000)  # the schemes of AT_300K read where MADDPG-p stops
    means = {lab: report.final_per_seed(short_runs, "PP-N2-v0", lab).mean() for lab in labels}
    assert max(means, key=means.get) == "MADDPG-p" and sorted(means.values())[-2] == means["ATOC"]
    assert {report.final_pair(short_runs, "PP-N2-v0", "MADDPG-p", b)[2] for b in SIX} == {200_000}
    trend = report.trend_table(short_runs, envs=["PP-N2-v0"], schemes=["MADDPG", "MADDPG-p", "IS"])
    assert (trend["steps"] == 200_000).all() and (trend["trend"] == "rising").all()
    fig6 = " ".join((BOOK / "experiments" / "fig6.md").read_text().split())
    assert f"all three still rising (gains over the second half of the run {', '.join(trend['gain'].iloc[:2])} and {trend['gain'].iloc[2]})" in fig6
    ci = {pair: report.difference_ci(*report.final_pair(short_runs, "PP-N2-v0", *pair)[:2]) for pair in (("IS", "MADDPG-p"), ("MADDPG-p", "MADDPG"))}
    assert ci["IS", "MADDPG-p"][0] < 0 and all(lo < 0 < hi for _, lo, hi in ci.values())
    assert "so claim 21 stays *inconclusive* at twice the budget, its point estimate still on the other side of the paper's" in fig6
    assert f"MADDPG-p's mean is the highest of the seven schemes stored there (ATOC's is {means['ATOC']:.1f}" in fig6
    x = report.final_per_seed(short_runs, "PP-N2-v0", "MADDPG-p")
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"MADDPG-p ends at {report.quote(x)} (" + ", ".join(f"{v:.1f}" for v in x[:-1]) + f" and {x[-1]:.1f}), the highest mean of the seven" in repro
    m = load_metrics(BOOK / "results" / run).groupby("step")[["wall_time_s", "cpu_time_s"]].max().loc[200_000]
    assert (f"The 200,000-step PP $N=2$ run logged {m['wall_time_s']:,.0f} s of training wall time and {m['cpu_time_s']:,.0f} s of CPU time, "
            f"beside other training jobs and test runs, against the dry run's 0.97 h from the start ({m['wall_time_s'] / 3600 / 0.97:.2f}x and "
            f"{m['cpu_time_s'] / 3600 / 0.97:.2f}x;") in fig6
    assert_repeats_stored(run, run.replace("200000steps", "100000steps"))  # its first 100,000 steps, every logged number


FIG6_PP_N2_300K = "PP-N2-v0__maddpg_p-H5__300000steps__seeds0-1-2-3-4__short"


def trend_phrase(trend) -> str:
    """Three curves' trends as the pages write them: "all three still rising (gains over the second half of the run A, B
    and C)" where they agree, each gain with its scheme and trend where they do not."""
    gains = trend["gain"].tolist()
    if trend["trend"].nunique() == 1:
        word = trend["trend"].iloc[0]
        return (f"all three {'still rising' if word == 'rising' else word} (gains over the second half of the run "
                f"{', '.join(gains[:-1])} and {gains[-1]})")
    parts = [f"{g} ({s}, {w})" for g, s, w in zip(gains, trend["scheme"], trend["trend"])]
    return f"gains over the second half of the run {', '.join(parts[:-1])} and {parts[-1]}"


def fig6_pp_n2_300k_sentences(short_runs) -> dict[str, str]:
    """What fig6.md and the reproduction page say of PP N=2 at 300,000 steps, where MADDPG-p, MADDPG and IS all reach
    it: each a sentence the stored runs give (the test below asserts each; the rule's verdict of IS minus MADDPG-p is
    claim 21's)."""
    from is_core.runs import load_metrics

    env, three = "PP-N2-v0", ("MADDPG", "MADDPG-p", "IS")
    f = {lab: report.final_per_seed(short_runs, env, lab) for lab in three}
    seeds = ", ".join(f"{v:.1f}" for v in f["MADDPG-p"][:-1]) + f" and {f['MADDPG-p'][-1]:.1f}"
    d = {pair: report.quote_difference(f[pair[0]], f[pair[1]]) for pair in (("IS", "MADDPG-p"), ("MADDPG-p", "MADDPG"), ("IS", "MADDPG"))}
    _, lo, hi = report.difference_ci(f["IS"], f["MADDPG-p"])
    v = report.order_verdict(lo, hi)
    claim21 = f"so claim 21 {'stays' if v == 'inconclusive' else 'is'} *{v}* at 300,000 steps"
    trend = report.trend_table(short_runs, envs=[env], schemes=list(three))
    means = {lab: report.final_per_seed(short_runs, env, lab).mean() for lab in SIX + ("MADDPG-p",)}
    rank = sorted(means, key=means.get, reverse=True).index("MADDPG-p")
    m = load_metrics(BOOK / "results" / FIG6_PP_N2_300K).groupby("step")[["wall_time_s", "cpu_time_s"]].max().loc[300_000]
    price = plan_prices("2026-12-25-fig6-pp-n2-maddpg-p-short-300k.csv")[0]["MADDPG-p"]
    return {
        "fig6 result": (f"MADDPG ends at {report.quote(f['MADDPG'])}, MADDPG-p at {report.quote(f['MADDPG-p'])} ({seeds}) and IS at "
                        f"{report.quote(f['IS'])}, {trend_phrase(trend)}: IS minus MADDPG-p is {d['IS', 'MADDPG-p']}, {claim21}, "
                        f"MADDPG-p minus MADDPG is {d['MADDPG-p', 'MADDPG']} and IS minus MADDPG {d['IS', 'MADDPG']}"),
        "fig6 rank": (f"MADDPG-p's mean is the {['highest', 'second highest', 'third highest', 'fourth highest', 'fifth highest', 'sixth highest', 'lowest'][rank]} "
                      f"of the seven schemes stored there ("
                      + ", ".join(f"{lab}'s is {means[lab]:.1f}" for lab in sorted((k for k in means if k != "MADDPG-p"), key=means.get, reverse=True)[:2])
                      + ", {doc}`../reproduction`)"),
        "fig6 cost": (f"The 300,000-step PP $N=2$ run logged {m['wall_time_s']:,.0f} s of training wall time and {m['cpu_time_s']:,.0f} s "
                      f"of CPU time against the dry run's {price:.2f} h from the start ({m['wall_time_s'] / 3600 / price:.2f}x and "
                      f"{m['cpu_time_s'] / 3600 / price:.2f}x; saved in `book/plans`;"),
        "reproduction": (f"MADDPG-p ends at {report.quote(f['MADDPG-p'])} ({seeds}) and IS at {report.quote(f['IS'])}: IS minus "
                         f"MADDPG-p is {d['IS', 'MADDPG-p']}, {claim21}, and MADDPG-p minus MADDPG is {d['MADDPG-p', 'MADDPG']}"),
    }


def test_the_fig6_pages_quote_pp_n2s_300k_maddpg_p_run(short_runs):
    """fig6.md and the reproduction page at 300,000 steps on PP N=2 (fig6_pp_n2_300k_sentences), and the run: trained
    from the start with its kernels set to AVX2, as its record says, its first 200,000 steps repeat every logged number
    of the stored 200,000-step run."""
    from is_core.runs import read_record

    assert {report.final_pair(short_runs, "PP-N2-v0", "MADDPG-p", b)[2] for b in SIX} == {300_000}
    said = fig6_pp_n2_300k_sentences(short_runs)
    fig6 = " ".join((BOOK / "experiments" / "fig6.md").read_text().split())
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    for key, sentence in said.items():
        assert sentence in (repro if key == "reproduction" else fig6), key
    assert "Claim 21 is judged at 300,000 steps and claim 22 at 200,000." in repro
    assert read_record(BOOK / "results" / FIG6_PP_N2_300K)["machine"]["cpu_capability"] == "AVX2"
    assert_repeats_stored(FIG6_PP_N2_300K, FIG6_PP_N2_300K.replace("300000steps", "200000steps"))
    rerun = " ".join((BOOK / "rerun.md").read_text().split())
    assert ("So does Fig. 6's MADDPG-p on PP $N=2$, trained from the start to 300,000 steps on 2026-12-25 on a machine whose "
            "torch kernels are AVX512, with them set to AVX2 (`ATEN_CPU_CAPABILITY=avx2`, which its `config.json` records): its "
            "first 200,000 steps repeat every logged number of the stored 200,000-step run") in rerun


def test_the_fig6_pages_table_at_100k_and_200k_is_the_stored_runs(short_runs):
    """fig6.md's table of final performance at 100,000, 200,000 and (PP N=2) 300,000 steps: each row, in order, from
    the stored runs' evaluations up to its budget (report.final_per_seed, report.final_pair at that budget)."""
    text = (BOOK / "experiments" / "fig6.md").read_text()
    rows = []
    for steps in (100_000, 200_000, 300_000):
        upto = report.one_run_per_seed(short_runs)
        upto = upto[upto["step"] <= steps]
        for env, name in (("PP-N2-v0", "PP $N=2$"), ("PP-N3-v0", "PP $N=3$")) if steps < 300_000 else (("PP-N2-v0", "PP $N=2$"),):
            cells = [report.quote(report.final_per_seed(upto, env, lab)) for lab in ("MADDPG", "MADDPG-p", "IS")]
            for a, b in (("IS", "MADDPG-p"), ("MADDPG-p", "MADDPG"), ("IS", "MADDPG")):
                x, y, reached = report.final_pair(upto, env, a, b)
                assert reached == steps
                cells.append(report.quote_difference(x, y))
            rows.append(f"| {name} | {steps:,} | " + " | ".join(cells) + " |")
    assert "\n".join(rows) in text


def test_the_fig6_pages_quote_pp_n3s_200k_maddpg_p_run(short_runs):
    """fig6.md and the reproduction page at 200,000 steps on PP N=3: MADDPG-p's seeds the widest spread of the seven
    schemes, the three of Fig. 6 still rising, IS minus MADDPG-p above zero in its point estimate only (claim 22
    inconclusive), MADDPG-p's lead over MADDPG no longer above zero while IS's is; the run's seeds and logged cost."""
    from is_core.runs import load_metrics

    env, run = "PP-N3-v0", "PP-N3-v0__maddpg_p-H5__200000steps__seeds0-1-2-3-4__short"
    short_runs = upto(short_runs, 200_000)  # the page's budget, whichever longer runs land (AT_300K)
    spread = {lab: report.final_per_seed(short_runs, env, lab).std(ddof=1) for lab in SIX + ("MADDPG-p",)}
    assert max(spread, key=spread.get) == "MADDPG-p"
    assert {report.final_pair(short_runs, env, "MADDPG-p", b)[2] for b in SIX} == {200_000}
    trend = report.trend_table(short_runs, envs=[env], schemes=["MADDPG", "MADDPG-p", "IS"])
    assert (trend["steps"] == 200_000).all() and (trend["trend"] == "rising").all()
    fig6 = " ".join((BOOK / "experiments" / "fig6.md").read_text().split())
    x = report.final_per_seed(short_runs, env, "MADDPG-p")
    seeds = ", ".join(f"{v:.1f}" for v in x[:-1]) + f" and {x[-1]:.1f}"
    assert f"MADDPG-p at {report.quote(x)} ({seeds}: the widest spread of the seven schemes there)" in fig6
    assert f"all three still rising (gains over the second half of the run {', '.join(trend['gain'].iloc[:2])} and {trend['gain'].iloc[2]})" in fig6
    ci = {pair: report.difference_ci(*report.final_pair(short_runs, env, *pair)[:2]) for pair in
          (("IS", "MADDPG-p"), ("MADDPG-p", "MADDPG"), ("IS", "MADDPG"))}
    assert ci["IS", "MADDPG-p"][0] > 0 and all(lo < 0 < hi for _, lo, hi in (ci["IS", "MADDPG-p"], ci["MADDPG-p", "MADDPG"]))
    assert ci["IS", "MADDPG"][1] > 0
    assert "so claim 22 stays *inconclusive* at twice the budget, its point estimate on the paper's side" in fig6
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"MADDPG-p ends at {report.quote(x)} ({seeds}) and IS at {report.quote(report.final_per_seed(short_runs, env, 'IS'))}" in repro
    assert "so claim 22 stays *inconclusive* at twice the budget, its point estimate on the paper's side" in repro
    assert "Claim 21 is judged at 300,000 steps and claim 22 at 200,000." in repro
    m = load_metrics(BOOK / "results" / run).groupby("step")[["wall_time_s", "cpu_time_s"]].max().loc[200_000]
    assert (f"The 200,000-step PP $N=3$ run logged {m['wall_time_s']:,.0f} s of training wall time and {m['cpu_time_s']:,.0f} s of CPU "
            f"time, beside PP $N=4$'s DIAL run and test runs, against the dry run's 1.77 h from the start "
            f"({m['wall_time_s'] / 3600 / 1.77:.2f}x and {m['cpu_time_s'] / 3600 / 1.77:.2f}x;") in fig6
    assert_repeats_stored(run, run.replace("200000steps", "100000steps"))  # its first 100,000 steps, every logged number


def test_the_fig6_page_quotes_the_100k_maddpg_p_runs_job_times_and_pp_n4_atocs_seeds():
    """fig6.md: the 100,000-step MADDPG-p runs' job times (the sweep log's) are 1.000-1.025x their
    logged training wall time, as in the Fig. 3 cost table; fig3.md: ATOC's seeds on PP N=4 (the
    steps each first passed a return of 30, and the critics' mean Q at 100,000 steps) as stored."""
    from is_core.runs import load_metrics

    text = " ".join((BOOK / "experiments" / "fig6.md").read_text().split())
    m = re.search(r"the 100,000-step ones took ([\d,]+) s \(PP \$N=2\$.*?\) and ([\d,]+) s \(PP \$N=3\$", text)
    assert m
    for env, quoted in zip(("PP-N2-v0", "PP-N3-v0"), m.groups()):
        w = load_metrics(BOOK / "results" / f"{env}__maddpg_p-H5__100000steps__seeds0-1-2-3-4__short")
        wall = w[w["seed"] == 0].set_index("step")["wall_time_s"][100_000]
        assert 1.0 <= int(quoted.replace(",", "")) / wall <= 1.025
    a = load_metrics(BOOK / "results" / "PP-N4-v0__atoc__100000steps__seeds0-1-2-3-4__short")
    ret = a.pivot(index="step", columns="seed", values="eval_return")
    first = {s: int(ret.index[ret[s] > 30].min()) for s in (0, 1, 3)}
    assert all(not (ret[s] > 30).any() for s in (2, 4))
    q = a[a["step"] == 100_000].set_index("seed")["q_mean"]
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert (f"seeds 0, 1 and 3 first passed a return of 30 at {first[0]:,}, {first[1]:,} and {first[3]:,} steps") in fig3
    assert (f"the three critics' mean $Q$ rose to {q[[0, 1, 3]].min():.2f}-{q[[0, 1, 3]].max():.2f} at 100,000 steps, "
            f"the other two to {q[2]:.2f} and {q[4]:.2f}") in fig3


def test_the_performance_page_quotes_the_clock_factors_leave_one_out_errors():
    """book/performance.md: the dry run's model with and without the clock as a factor, each stored
    `short` run left out in turn, over the runs that book/results/bench/estimate.md lists (the pool
    the page was written from): counts, the fitted wall/CPU ratio, the errors before and after."""
    from is_core.runs import load_all_metrics
    from is_core.sweep import estimate_errors, loglinear_rate, run_rates

    listed = re.findall(r"^\| `([^`]+)` \|", (BOOK / "results" / "bench" / "estimate.md").read_text(), flags=re.M)
    rates = run_rates(load_all_metrics(BOOK / "results", complete_only=True))
    rates = rates[rates["run"].isin(listed) | (rates["recipe"] != "short")].reset_index(drop=True)  # other recipes: data only
    assert len(listed) == 77 and rates["run"].isin(listed).sum() == 77, (
        "estimate.md was re-run: the performance page's paragraph on the clock factor quotes the 77-run pool; update it")
    clocks = rates[rates["recipe"] == "short"].set_index("run")["clock"]

    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_estimate", BOOK.parent / "benchmarks" / "bench_estimate.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)

    def summary(x):  # the benchmark's own summary line, split into its three numbers
        m = re.fullmatch(r"median error (\S+), (\S+) within 1\.5x, worst (\S+) \(\d+ runs\)", bench.summary(x))
        return m[1], m[2], m[3]

    new = estimate_errors(rates, "short").set_index("run")["loglinear"]
    old = estimate_errors(rates.drop(columns="clock"), "short").set_index("run")["loglinear"]
    cpu = clocks[clocks == "cpu"].index
    (om, ow, ox), (nm, nw, nx) = summary(old), summary(new)
    (cm, cw, cx), (dm, dw, dx) = summary(old[cpu]), summary(new[cpu])
    # the fitted wall/CPU ratio: the model is additive in log rate, so any variant and setting gives it
    pool = rates[rates["recipe"] == "short"]
    wall = loglinear_rate(pool, "MADDPG", "PP-N2-v0", "short", clock="wall") / loglinear_rate(pool, "MADDPG", "PP-N2-v0", "short")
    text = " ".join((BOOK / "performance.md").read_text().split())
    assert (f"By then {len(cpu)} of the {len(clocks)} finished `short` runs were timed by their CPU seconds "
            f"(the 100,000-step runs retrained on one machine) and {len(clocks) - len(cpu)} by the wall clock") in text
    assert f"a wall-timed rate comes out at {wall:.2f} of a CPU-timed one" in text
    assert f"they were estimated a median {cm} off ({cw} within 1.5x, worst {cx}), mostly too slow" in text
    assert (old[cpu] < 1).mean() > 0.5
    assert (f"Over all {len(clocks)} runs this took the share within 1.5x from {ow} to {nw} (median error {om} to {nm}, "
            f"worst {ox} to {nx}), over the {len(cpu)} CPU-timed runs from {cw} to {dw} ({cm} to {dm}, worst {cx} to {dx})") in text
    assert f"- log-linear: median error {nm}, {nw} within 1.5x, worst {nx} ({len(clocks)} runs)" in (BOOK / "results" / "bench" / "estimate.md").read_text()
    # what it did to the dry run's prices: the same pool, the jobs still to train
    from is_core.sweep import jobs, measured_rate

    def hours(experiment, match, table):
        todo = [j for j in jobs([experiment], "short-100k", BOOK / "results") if match in j.name]
        return sum(j.config.total_steps * len(j.config.seeds) / measured_rate(j, BOOK / "results", table) / 3600 for j in todo)

    blind = rates.drop(columns="clock")
    tj4 = (hours("fig3-tj-n4", "TJ-N4", blind), hours("fig3-tj-n4", "TJ-N4", rates))
    po = (hours("table1", "PP-N3-PO", blind), hours("table1", "PP-N3-PO", rates))
    from is_core import sweep

    paper_is = next(j for j in jobs(["fig3-pp-n4"], "paper-300k", BOOK / "results") if "is-H5" in j.name)
    fitted = measured_rate(paper_is, BOOK / "results", rates)
    sweep.MIN_RUNS_PER_CLOCK, kept = 1, sweep.MIN_RUNS_PER_CLOCK
    try:
        one_run = measured_rate(paper_is, BOOK / "results", rates)
    finally:
        sweep.MIN_RUNS_PER_CLOCK = kept
    assert (f"it priced the `paper` preset's IS on PP $N=4$ at {one_run:.0f} environment steps per second, "
            f"where the pool's wall-timed runs give {fitted:.0f})") in text
    assert f"wherever its pool holds at least five runs of each (`is_core.sweep.MIN_RUNS_PER_CLOCK`;" in text and kept == 5
    assert (f"all six of TJ $N=4$ at 100,000 steps from {tj4[0]:.2f} to {tj4[1]:.2f} CPU hours and PP $N=3$ partially "
            f"observable's IS from {po[0]:.2f} to {po[1]:.2f}") in text


def test_the_pages_quote_tj_n4_maddpgs_stored_run_beside_its_retrain(short_runs):
    """TJ N=4's MADDPG, retrained from the start to 100,000 steps, does not repeat the stored
    50,000-step run: the pages quote both runs' 50,000-step finals, Comm-OA minus MADDPG against
    the stored run (inside the margin) and the rounding difference where the two part."""
    from is_core.runs import load_metrics

    env, stored = "TJ-N4-v0", "TJ-N4-v0__maddpg__50000steps__seeds0-1-2-3-4__short"
    d = report.one_run_per_seed(short_runs[short_runs["env"] == env])
    old = short_runs[short_runs["run"] == stored]
    assert len(old) and d[d["label"] == "MADDPG"]["run"].unique().tolist() == [stored.replace("50000steps", "100000steps")]
    new50 = report.final_per_seed(d[d["step"] <= 50_000], env, "MADDPG")
    old50 = report.final_per_seed(old, env, "MADDPG")
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"MADDPG {report.quote(new50)} (the stored 50,000-step run, the same config and seeds, gave {report.quote(old50)})" in text
    old_comm = report.final_per_seed(short_runs[short_runs["run"] == stored.replace("maddpg", "comm_oa")], env, "Comm-OA")
    new_comm = report.final_per_seed(d[d["step"] <= 50_000], env, "Comm-OA")
    assert (f"At 50,000 steps it was {report.quote_difference(old_comm, old50)} between the two stored runs (*reproduced*), and is "
            f"{report.quote_difference(new_comm, new50)} between the two retrains (*inconclusive*, past the margin)") in text
    assert f"Comm-OA -6.9 [-11.3, -2.5] (stored: {report.quote(old_comm)})" in text and report.quote(new_comm) == "-6.9 [-11.3, -2.5]"
    assert f"MADDPG's 5-seed mean at 50,000 steps moved by {sum(old50) / 5 - sum(new50) / 5:.1f} and this verdict with it" in text
    a100, b100, bud = report.final_pair(d, env, "Comm-OA", "MADDPG")
    assert bud == 100_000 and f"Comm-OA minus MADDPG, judged at 100,000 steps, is {report.quote_difference(a100, b100)}, inside" in text
    a = load_metrics(BOOK / "results" / stored).set_index(["seed", "step"])
    b = load_metrics(BOOK / "results" / stored.replace("50000steps", "100000steps")).set_index(["seed", "step"])
    assert (a.loc[(slice(None), 7_500), "eval_return"] == b.loc[(slice(None), 7_500), "eval_return"]).all()
    rerun = " ".join((BOOK / "rerun.md").read_text().split())
    assert (f"seed 4's critic loss reads {b.loc[(4, 10_000), 'critic_loss']:.6f} against the stored {a.loc[(4, 10_000), 'critic_loss']:.6f}, "
            f"and by the next evaluation (12,500 steps) the returns differ (seed 0: {b.loc[(0, 12_500), 'eval_return']:.1f} against "
            f"{a.loc[(0, 12_500), 'eval_return']:.1f})") in rerun
    assert f"is {report.quote(new50)} retrained against {report.quote(old50)} stored" in rerun
    assert "All six on TJ $N=4$ part from their stored runs the same way; for MADDPG, at the first gradient step" in rerun
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert f"do not repeat the stored 50,000-step runs ({report.quote(old50)} there for MADDPG" in fig3
    from is_core.report import trend_table

    tr = trend_table(short_runs[short_runs["label"] == "MADDPG"], envs=[env]).iloc[0]
    assert tr["steps"] == 100_000 and tr["trend"] == "flat or undecided"
    assert (f"*At 100,000 steps* MADDPG ends at {report.quote(report.final_per_seed(d, env, 'MADDPG'))}, "
            f"having gained {tr['gain']} over its second half (level by the rule)") in text


def test_the_tj_n4_bullets_quote_dials_retrain_beside_its_stored_run(short_runs):
    """TJ N=4's DIAL, retrained from the start to 100,000 steps, does not repeat the stored
    50,000-step run either: the page quotes both, IS minus DIAL against each (the retrain's interval
    excludes zero, the stored run's did not), and DIAL minus MADDPG at 100k and between both pairs at 50k."""
    from is_core.report import trend_table

    env, stored = "TJ-N4-v0", "TJ-N4-v0__dial__50000steps__seeds0-1-2-3-4__short"
    d = report.one_run_per_seed(short_runs[short_runs["env"] == env])
    assert d[d["label"] == "DIAL"]["run"].unique().tolist() == [stored.replace("50000steps", "100000steps")]
    d50 = d[d["step"] <= 50_000]
    old = report.final_per_seed(short_runs[short_runs["run"] == stored], env, "DIAL")
    new = report.final_per_seed(d50, env, "DIAL")
    is50 = report.final_per_seed(d50, env, "IS")
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"DIAL {report.quote(new)} (stored: {report.quote(old)})" in text
    is_stored = report.final_per_seed(short_runs[short_runs["run"] == stored.replace("dial", "is-H5")], env, "IS")
    assert f"Between the retrains IS minus MADDPG is {report.quote_difference(is50, report.final_per_seed(d50, env, 'MADDPG'))}, IS minus DIAL {report.quote_difference(is50, new)}" in text
    assert (f"between the stored runs they were {report.quote_difference(is_stored, report.final_per_seed(short_runs[short_runs['run'] == stored.replace('dial', 'maddpg')], env, 'MADDPG'))}, "
            f"{report.quote_difference(is_stored, old)}," in text)
    assert f"While only DIAL had been retrained, IS minus DIAL read {report.quote_difference(is_stored, new)}, an interval above zero" in text
    old_maddpg = report.final_per_seed(short_runs[short_runs["run"] == stored.replace("dial", "maddpg")], env, "MADDPG")
    a, b, bud = report.final_pair(d, env, "DIAL", "MADDPG")
    tr = trend_table(short_runs[short_runs["label"] == "DIAL"], envs=[env]).iloc[0]
    assert bud == 100_000 and tr["steps"] == 100_000 and tr["trend"] == "flat or undecided"
    assert (f"and DIAL at {report.quote(report.final_per_seed(d, env, 'DIAL'))}, having gained {tr['gain']} (level by the rule too). "
            f"DIAL minus MADDPG is {report.quote_difference(a, b)} at 100,000 steps (*inconclusive*; "
            f"{report.quote_difference(new, report.final_per_seed(d50, env, 'MADDPG'))} between the two retrains at 50,000 steps, "
            f"{report.quote_difference(old, old_maddpg)} between the stored runs)") in text


def test_the_tj_n3_bullets_quote_the_second_half_gains_at_100k(short_runs):
    """reproduction.md, TJ N=3 at 100,000 steps: every scheme's gain over its second half (none
    rising by the rule), and the trend bullet's DIAL and TarMAC, whose differences from MADDPG went
    from below zero at 50,000 steps to above it at 100,000."""
    from is_core.report import trend_table

    env = "TJ-N3-v0"
    t = trend_table(short_runs[short_runs["label"].isin(SIX)], envs=[env]).set_index("scheme")
    assert (t["steps"] == 100_000).all() and (t["trend"] == "flat or undecided").all()
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    g = t["gain"]
    assert (f"no curve is told apart from level over its second half (MADDPG {g['MADDPG']}, DIAL {g['DIAL']}, TarMAC {g['TarMAC']}, "
            f"Comm-OA {g['Comm-OA']}, ATOC {g['ATOC']}, IS {g['IS']})") in text
    d = report.one_run_per_seed(short_runs[short_runs["env"] == env])
    diff = {}
    for steps in (50_000, 100_000):
        for lab in ("DIAL", "TarMAC"):
            a, b, bud = report.final_pair(d[d["step"] <= steps], env, lab, "MADDPG")
            assert bud == steps
            diff[lab, steps] = sum(a) / len(a) - sum(b) / len(b)
    assert (f"(gains {g['DIAL']} and {g['TarMAC']}; their differences from MADDPG went from {diff['DIAL', 50_000]:.1f} and "
            f"{diff['TarMAC', 50_000]:.1f} at 50,000 steps to {diff['DIAL', 100_000]:+.1f} and {diff['TarMAC', 100_000]:+.1f} at 100,000") in text


def test_the_reproduction_page_quotes_the_retrains_that_are_replicates(short_runs):
    """reproduction.md, "Retrains as replicates": the stored runs whose longer retrain logged no seed
    the same are exactly the seven named (PP N=4's and TJ N=4's), each difference quoted, every
    interval containing zero, and the share of TJ N=4's span that MADDPG's moved."""
    from is_core.train import reference_returns

    pairs = report.retrain_pairs(short_runs)
    rep = pairs[pairs["same_seeds"] == 0]
    pp4 = ("DIAL", "TarMAC", "Comm-OA", "ATOC", "IS (H=3)", "IS (H=7)", "IS (no attention)", "IS", "MADDPG")
    assert sorted(zip(rep["env"], rep["label"], rep["budget"])) == sorted(
        [("PP-N4-v0", lab, 50_000) for lab in pp4] + [("PP-N4-v0", lab, 100_000) for lab in ("IS", "MADDPG")]
        + [("TJ-N4-v0", lab, 50_000) for lab in SIX])
    assert (rep["seeds"] == 5).all() and rep["contains_zero"].all()
    n = WORDS[len(rep)]
    at100 = rep[rep["budget"] == 100_000].set_index("label")
    rep = rep[rep["budget"] == 50_000]
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    is100, m100 = at100.loc["IS"], at100.loc["MADDPG"]
    assert (f"at 100,000 steps PP $N=4$'s IS gives {is100['difference']} ({is100['retrained']} against {is100['stored']}: "
            f"two seeds of the retrain took off before 100,000 steps, none of the stored run's) and its MADDPG {m100['difference']} "
            f"({m100['retrained']} against {m100['stored']}: one seed of the retrain took off at 97,500 steps") in text
    assert f"{n.capitalize()} pairs of stored runs are replicates." in text
    assert f"All {n} intervals contain zero" in text and f"{n} pairs cannot show the intervals too wide" in text
    assert f"(all {n} would with probability {0.95 ** (len(rep) + len(at100)):.2f}, were they independent)" in text
    # every other pair repeated all its seeds but PP N=2's DIAL (seeds 0-2): its stored 100,000-step run beside the stored
    # 50,000-step run and beside the 200,000-step run (which repeats the 50,000-step run, all five seeds)
    rest = pairs[pairs["same_seeds"] > 0]
    assert rest.loc[rest["same_seeds"] < rest["seeds"], ["env", "label", "budget", "same_seeds"]].values.tolist() == [
        ["PP-N2-v0", "DIAL", 50_000, 3], ["PP-N2-v0", "DIAL", 100_000, 3]]
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    d = rep.set_index(["env", "label"])["difference"]
    pp = (", ".join(f"{d[('PP-N4-v0', lab)]} for {lab}" for lab in pp4[:-1]) + f" and {d[('PP-N4-v0', 'MADDPG')]} for MADDPG")
    tj = ", ".join(f"{d[('TJ-N4-v0', lab)]} for {lab}" for lab in SIX[:-1]) + f" and {d[('TJ-N4-v0', 'IS')]} for IS"
    assert f"{WORDS[len(rep) - 2].capitalize()} stored 50,000-step runs were retrained from the start to 100,000 steps" in text
    assert f"at 50,000 steps is, on PP $N=4$, {pp}, and on TJ $N=4$ {tj}; " in text
    ref = reference_returns("TJ-N4-v0")
    shift = -float(d[("TJ-N4-v0", "MADDPG")].split()[0])
    assert f"TJ $N=4$'s MADDPG moved by {shift:.1f}, {shift / (ref['heuristic'] - ref['random']):.0%} of that setting's span" in text
    assert f"and DIAL's {d[('TJ-N4-v0', 'DIAL')].split()[0]} took IS minus DIAL" in text


def test_the_reproduction_page_quotes_what_tj_n4s_100k_runs_cost_in_all():
    """reproduction.md, "Not yet stored": the six TJ N=4 100,000-step runs' CPU and training wall
    time in all, as their folders logged them (last step of one seed)."""
    from is_core.runs import load_metrics

    cpu = wall = 0.0
    for label in SIX:
        m = load_metrics(BOOK / "results" / f"TJ-N4-v0__{FOLDER_SCHEME[label]}__100000steps__seeds0-1-2-3-4__short")
        last = m[(m["step"] == 100_000)].iloc[0]
        cpu, wall = cpu + last["cpu_time_s"], wall + last["wall_time_s"]
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"took {cpu / 3600:.1f} CPU hours in all ({wall / 3600:.1f} hours of training wall time) against the dry run's 4.9" in text


def test_the_pp_n4_bullet_quotes_is_at_200k_as_its_merged_run_gives_it(short_runs):
    """reproduction.md's "At 200,000 steps (IS only)" bullet: PP N=4's IS read from its 200,000-step run,
    merged from two seed shards (each seed's final performance, when it first passed a return of 30, the
    seed mean at the end, the critics' mean Q, the share of the span to the heuristic, the 150,000-step
    reading), the only scheme there past 100,000 steps; and the authors' code's last recorded evaluation."""
    from is_core import parity
    from is_core.shards import shard_seeds
    from is_core.train import reference_returns

    run = PP_N4_IS_200K
    assert shard_seeds(BOOK / "results" / run) == [(0, 1, 2), (3, 4)]
    d = report.one_run_per_seed(short_runs[short_runs["env"] == "PP-N4-v0"])
    assert set(d[d["label"] == "IS"]["run"]) == {PP_N4_IS_300K}  # its shards continued: its first 200,000 steps are this run's
    d = d[d["step"] <= 200_000]
    g = d[d["label"] == "IS"]
    assert g["step"].max() == 200_000
    assert (d[~d["label"].isin(PP_N4_200K + PP_N4_300K_FROM_START)].groupby("label")["step"].max() <= 100_000).all()
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    finals = report.final_by_seed(d, "PP-N4-v0", "IS")
    ref = reference_returns("PP-N4-v0")
    x = report.final_per_seed(d, "PP-N4-v0", "IS")
    share = (x.mean() - ref["random"]) / (ref["heuristic"] - ref["random"])
    assert (f"IS ends at {report.quote(x)}, every seed far above random actions (final performance "
            + ", ".join(f"{v:.1f}" for v in finals.iloc[:-1]) + f" and {finals.iloc[-1]:.1f}) and the mean about half of the way "
            f"from random actions to the heuristic ({share:.2f} of that span)") in text
    assert 0.45 < share < 0.55 and finals.min() > 10 * ref["random"]
    curves = g.pivot(index="step", columns="seed", values="eval_return")
    mean = curves.mean(axis=1)
    first = [s for s in mean.index if (mean.loc[s:] > ref["random"]).all()][0]
    at150 = report.quote(report.final_per_seed(d[d["step"] <= 150_000], "PP-N4-v0", "IS"))
    assert (f"its seed mean stayed above 6.2 at every evaluation from {first:,} steps on and ends at {mean.loc[200_000]:.2f} "
            f"({at150} at 150,000 steps)") in text
    passed = list(first_past_30(curves).values())
    assert ("Its seeds first passed a return of 30 at " + ", ".join(f"{s:,}" for s in passed[:-1])
            + f" and {passed[-1]:,} steps (seeds 0 to 4), and its critics' mean $Q$ rose to "
            f"{g[g['step'] == 200_000]['q_mean'].mean():.2f} at 200,000") in text
    assert min(passed) == 92_500 and max(passed) == 120_000
    atoc = d[d["label"] == "ATOC"].pivot(index="step", columns="seed", values="eval_return")
    atoc_first = sorted(first_past_30(atoc).values())
    assert f"later than ATOC's three (which first passed 30 at {atoc_first[0]:,}-{atoc_first[-1]:,} steps)" in text
    authors = parity.load_anchors()
    last = authors[authors["step"] == authors["step"].max()].iloc[0]
    assert last["step"] == 100_000 and f"(test return {last['eval_return']:.1f} at 100,000 steps, {{doc}}`authors_code`)" in text
    assert f"At 200,000 steps IS passes it ({report.quote(x)} against random actions' 6.2, above)" in text
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert (f"IS {report.quote(x)}, every one of its seeds learned (each first passed a return of 30 between "
            f"{min(passed):,} and {max(passed):,} steps)") in fig3
    early = curves.loc[:100_000]
    took_off = first_past_30(early)
    at100 = report.final_by_seed(d[d["step"] <= 100_000], "PP-N4-v0", "IS")
    assert took_off == {2: 92_500, 3: 97_500} and (
        f"two of IS's seeds took off before 100,000 steps (seeds 2 and 3 first passed a return of 30 at 92,500 and 97,500 steps; "
        f"final performance {at100[2]:.1f} and {at100[3]:.1f})") in fig3


def test_the_pp_n4_bullet_quotes_maddpg_at_200k_as_its_run_gives_it(short_runs):
    """reproduction.md's "At 200,000 steps (MADDPG and IS)" bullet and the bar: PP N=4's MADDPG read from its
    200,000-step run (each seed's final performance, when it first passed a return of 30, which seed stayed far
    above random actions, the critics' mean Q, the 150,000-step reading, the share of the span), and how far
    its interval's lower end is from random actions'."""
    from is_core.train import reference_returns

    d = report.one_run_per_seed(short_runs[short_runs["env"] == "PP-N4-v0"])
    assert set(d[d["label"] == "MADDPG"]["run"]) == {PP_N4_MADDPG_300K}  # continued from the 200,000-step run: its first 200,000 steps
    d = d[d["step"] <= 200_000]
    g = d[d["label"] == "MADDPG"]
    assert g["step"].max() == 200_000 and g.drop(columns=["run", "total_steps"]).reset_index(drop=True).equals(
        short_runs[short_runs["run"] == PP_N4_MADDPG_200K].drop(columns=["run", "total_steps"]).reset_index(drop=True))
    ref = reference_returns("PP-N4-v0")
    x = report.final_per_seed(d, "PP-N4-v0", "MADDPG")
    finals = ", ".join(f"{v:.1f}" for v in x[:-1]) + f" and {x[-1]:.1f}"
    share = (x.mean() - ref["random"]) / (ref["heuristic"] - ref["random"])
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"MADDPG ends at {report.quote(x)} (final performance {finals}; {share:.2f} of the span), an interval that reaches below random" in text
    curves = g.pivot(index="step", columns="seed", values="eval_return")
    passed = list(first_past_30(curves).values())
    assert ("(first at " + ", ".join(f"{s:,}" for s in passed[:-1]) + f" and {passed[-1]:,} steps, seeds 0 to 4)") in text
    # only seed 4 stayed far above random actions (at 30 or more) after it first passed 30; every other one fell below 30 again
    stayed = [k for k, c in curves.items() if (c.loc[passed[k]:] >= 30).all()]
    assert stayed == [4] and all((c.loc[passed[k]:] < 30).any() for k, c in curves.items() if k != 4)
    assert f"seed 1 evaluated at {curves.loc[192_500, 1]:.1f} at 192,500 steps and {curves.loc[200_000, 1]:.1f} at 200,000" in text
    at150 = report.quote(report.final_per_seed(d[d["step"] <= 150_000], "PP-N4-v0", "MADDPG"))
    assert f"its critics' mean $Q$ rose to {g[g['step'] == 200_000]['q_mean'].mean():.2f} at 200,000 ({at150} at 150,000 steps)" in text
    from is_core.experiments import mean_ci95

    _, lo, _ = mean_ci95(list(x))
    assert lo < ref["random"] and f"MADDPG did not, by {ref['random'] - lo:.1f} at its interval's lower end ({report.quote(x)}" in text
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert (f"MADDPG {report.quote(x)}, its interval reaching below random actions: every seed passed a return of 30 at some "
            f"evaluation (between {min(passed):,} and {max(passed):,} steps) but only seed 4 stayed far above random actions") in fig3


def test_the_pp_n4_bullets_quote_maddpg_at_300k_as_its_run_gives_it(short_runs):
    """reproduction.md's "At 300,000 steps (MADDPG)" bullet, the bar and fig3.md: PP N=4's MADDPG read from its 300,000-step
    run (continued from the 200,000-step run, whose every logged number its first 200,000 steps repeat): each seed's final
    performance, the share of the span, the 250,000-step reading, the seed mean, each seed's last evaluation below 30, the
    critics' mean Q, and how far its interval's lower end is above random actions'."""
    from is_core.experiments import mean_ci95
    from is_core.runs import load_metrics

    r = pp_n4_longest(short_runs, "MADDPG", PP_N4_MADDPG_300K)
    d, g, ref, x, share, curves, finals, at250 = r.d, r.g, r.ref, r.x, r.share, r.curves, r.finals, r.at250
    old = load_metrics(BOOK / "results" / PP_N4_MADDPG_200K)
    new = load_metrics(BOOK / "results" / PP_N4_MADDPG_300K)
    assert new[new["step"] <= 200_000].reset_index(drop=True).equals(old), "its first 200,000 steps are the 200,000-step run's"
    _, lo, _ = mean_ci95(list(x))
    assert x.min() > 10 * ref["random"] and lo > ref["random"]
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    mean = curves.mean(axis=1)
    assert (f"MADDPG ends at {report.quote(x)}, every seed far above random actions (final performance {finals}) and the mean a "
            f"little over half of the way from random actions to the heuristic ({share:.2f} of that span); it read {at250} at "
            f"250,000 steps, and its seed mean ends at {mean.loc[300_000]:.2f} (highest at {mean.idxmax():,} steps, {mean.max():.2f})") in text
    assert 0.5 < share < 0.6
    last_below = [int(c[c < 30].index.max()) for _, c in curves.items()]
    assert ("each evaluated below a return of 30 for the last time at " + ", ".join(f"{s:,}" for s in last_below[:-1])
            + f" and {last_below[-1]:,} steps (seeds 0 to 4)") in text
    assert f"Its critics' mean $Q$ rose to {g[g['step'] == 300_000]['q_mean'].mean():.2f} at 300,000" in text
    is_first = first_past_30(d[d["label"] == "IS"].pivot(index="step", columns="seed", values="eval_return"))
    first = first_past_30(curves)
    late = sorted(s for s in first.values() if s > max(is_first.values()))
    assert len(late) == 3 and (f"three of whose seeds took off after every seed of IS had (first passing a return of 30 at "
                               f"{late[0]:,}-{late[-1]:,} steps, IS's at {min(is_first.values()):,}-{max(is_first.values()):,})") in text
    assert f"at 300,000 steps MADDPG passes it too ({report.quote(x)}, its lower end {lo - ref['random']:.1f} above random actions')" in text
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert (f"MADDPG {report.quote(x)}, every one of its seeds far above random actions (final performance {x.min():.1f} to "
            f"{x.max():.1f}), {share:.2f} of the way from random actions to the heuristic") in fig3


def test_the_pp_n4_bullets_quote_is_at_300k_as_its_merged_run_gives_it(short_runs):
    """reproduction.md's "At 300,000 steps (MADDPG, DIAL and IS)" bullet, fig3.md, fig4.md and rerun.md: PP N=4's IS read from its
    300,000-step run, merged from its two seed shards, each continued from its 200,000-step checkpoint (the merged run's first
    200,000 steps are the 200,000-step run's): each seed's final performance, seed 3's evaluation above the heuristic, the share
    of the span, the 250,000-step reading, the seed mean, each seed's last evaluation below 30, the critics' mean Q; and the
    shards' job times (the sweep's log) within 1.000-1.025x of the training wall time each logged past 200,000 steps."""
    from is_core.runs import load_metrics
    from is_core.shards import shard_seeds

    run = BOOK / "results" / PP_N4_IS_300K
    assert shard_seeds(run) == [(0, 1, 2), (3, 4)]
    new, old = load_metrics(run), load_metrics(BOOK / "results" / PP_N4_IS_200K)
    assert new[new["step"] <= 200_000].reset_index(drop=True).equals(old), "its first 200,000 steps are the 200,000-step run's"
    r = pp_n4_longest(short_runs, "IS", PP_N4_IS_300K)
    d, g, ref, x, share, curves, finals, at250 = r.d, r.g, r.ref, r.x, r.share, r.curves, r.finals, r.at250
    mean = curves.mean(axis=1)
    top = curves[3]
    above = top[top > ref["heuristic"]]
    assert x.min() > 10 * ref["random"] and 0 < ref["heuristic"] - x[3] < 6 and (curves.drop(columns=3) < ref["heuristic"]).all().all()
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert mean.idxmax() == 300_000
    assert (f"IS ends at {report.quote(x)}, every seed far above random actions (final performance {finals}; seed 3's "
            f"within 6 of the heuristic's 290.4, and above it at {WORDS[len(above)]} of that seed's evaluations, the first at "
            f"{above.index[0]:,} steps, {above.iloc[0]:.1f}) "
            f"and the mean {share:.2f} of the way from random actions to the heuristic; it read {at250} at 250,000 steps, and its "
            f"seed mean ends at {mean.loc[300_000]:.2f}, its highest.") in text
    last_below = [int(c[c < 30].index.max()) for _, c in curves.items()]
    assert max(last_below) == 142_500 and (f"No seed of IS evaluated below a return of 30 after 142,500 steps (the last times at "
                                           + ", ".join(f"{s:,}" for s in last_below[:-1]) + f" and {last_below[-1]:,} steps, seeds 0 to 4)") in text
    assert f"its critics' mean $Q$ rose to {g[g['step'] == 300_000]['q_mean'].mean():.2f} at 300,000" in text
    assert f"and IS stays above it ({report.quote(x)})" in text
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert f"IS {report.quote(x)} (final performance {x.min():.1f} to {x.max():.1f}, {share:.2f} of the way)" in fig3
    fig4 = " ".join((BOOK / "experiments" / "fig4.md").read_text().split())
    assert f"and {report.quote(x)} at 300,000; from its 300,000-step run" in fig4
    walls = [new[(new["seed"] == min(part))].set_index("step")["wall_time_s"] for part in shard_seeds(run)]
    jobs = (4_142, 3_159)  # the sweep's log, each shard continued from 200,000 steps
    assert all(1.0 <= j / (w[300_000] - w[200_000]) <= 1.025 for j, w in zip(jobs, walls))
    rerun = " ".join((BOOK / "rerun.md").read_text().split())
    assert f"merged again, the first merged run continued so: {jobs[0]:,} s and {jobs[1]:,} s against the dry run's 0.99 h and 0.66 h" in rerun


def seeds_phrase(seeds) -> str:
    """"seed 3", "seeds 3 and 4", "seeds 0, 1 and 2": the pages' names for a set of seeds."""
    return ("seed " if len(seeds) == 1 else "seeds ") + listed_names([str(k) for k in sorted(seeds)])


def steps_list(steps) -> str:
    """Steps as the pages list them: "82,500", "82,500 and 100,000", "82,500, 100,000 and 152,500"."""
    return listed_names([f"{int(k):,}" for k in steps])


def from_the_start_sentences(r, label: str) -> list[str]:
    """The reproduction page's sentences on a PP N=4 scheme trained from the start to 300,000 steps, from its run ``r``
    (:func:`pp_n4_longest`): where it ends (each seed's final performance, which seeds are far above random actions, the
    share of the span, the 250,000-step reading), when each seed first passed a return of 30 and last evaluated below it
    (and which never passed it), and the critics' mean Q at 300,000 steps."""
    far = [k for k, v in enumerate(r.x) if v > 10 * r.ref["random"]]
    where = (f"every seed far above random actions (final performance {r.finals})" if len(far) == len(r.x) else
             f"{seeds_phrase(far)} far above random actions and {seeds_phrase(set(range(len(r.x))) - set(far))} not "
             f"(final performance {r.finals})")
    first = first_past_30(r.curves)
    last_below = {k: int(c[c < 30].index.max()) for k, c in r.curves.items() if k in first}
    passed = (f"Its seeds first passed a return of 30 at {steps_list(first.values())} steps and evaluated below it for the "
              f"last time at {steps_list(last_below.values())} steps (seeds 0 to 4)" if len(first) == len(r.curves.columns) else
              f"Its {seeds_phrase(first)} first passed a return of 30 at {steps_list(first.values())} steps and evaluated below "
              f"it for the last time at {steps_list(last_below.values())} steps, and {seeds_phrase(set(r.curves.columns) - set(first))} "
              "never passed it")
    q = r.g.groupby("step")["q_mean"].mean()
    assert q.loc[300_000] > q.loc[100_000]
    return [f"{label} ends at {report.quote(r.x)}, {where} and the mean {r.share:.2f} of the way from random actions to the "
            f"heuristic; it read {r.at250} at 250,000 steps.", passed, f"its critics' mean $Q$ rose to {q.loc[300_000]:.2f} at 300,000"]


#: the dry run's price of each from the start, in hours (the sweep's `--dry-run` before each was started, 2026-12-24/25)
PP_N4_FROM_START_PRICE_H = {"DIAL": 3.06, "TarMAC": 3.55, "Comm-OA": 2.40, "ATOC": 5.60}
PP_N4_FROM_START_RUNS = {lab: f"PP-N4-v0__{FOLDER_SCHEME[lab]}__300000steps__seeds0-1-2-3-4__short" for lab in PP_N4_300K_FROM_START}


@pytest.mark.parametrize("label", PP_N4_300K_FROM_START)
def test_the_pp_n4_bullets_quote_each_scheme_trained_from_the_start_to_300k_as_its_run_gives_it(short_runs, label):
    """reproduction.md's "At 300,000 steps" bullet and fig3.md: a PP N=4 scheme trained from the start to 300,000 steps
    (`short-300k`), read from that run, whose first 100,000 steps repeat the stored 100,000-step run's every logged number,
    all five seeds (so the pages' 100,000-step numbers did not move): each seed's final performance and which are far above
    random actions, the share of the span, the 250,000-step reading, each seed's first evaluation past 30 and last below it,
    the critics' mean Q; and its job's training wall and CPU time in fig3.md's cost table against the dry run's price."""
    import json

    run = PP_N4_FROM_START_RUNS[label]
    assert_repeats_stored(run, run.replace("300000steps", "100000steps"))  # its first 100,000 steps, every logged number
    assert json.loads((BOOK / "results" / run / "config.json").read_text())["machine"]["cpu_capability"] == "AVX2"
    r = pp_n4_longest(short_runs, label, run)
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    for sentence in from_the_start_sentences(r, label):
        assert sentence in text
    first = first_past_30(r.curves)
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert f"{label} {report.quote(r.x)} (final performance {r.x.min():.1f} to {r.x.max():.1f}, {r.share:.2f} of the way)" in fig3
    assert (f"its seeds first passing a return of 30 between {min(first.values()):,} and {max(first.values()):,} steps"
            if len(first) == 5 else f"its {seeds_phrase(first)} first passing a return of 30 at {steps_list(first.values())} steps") in fig3
    # its cost row: the dry run's price from the start (the ratios and logged times are the cost-table tests')
    price = PP_N4_FROM_START_PRICE_H[label]
    row = [line for line in (BOOK / "experiments" / "fig3.md").read_text().splitlines()
           if line.startswith(f"| PP $N=4$, 300,000 steps | {label} (from the start, ")]
    assert len(row) == 1 and f" s logged | {price:.2f} h | " in row[0]
    assert row[0].endswith("its first 100,000 steps repeat the stored 100,000-step run bit for bit |")


def test_the_pp_n4_verdicts_of_the_schemes_trained_from_the_start_to_300k(short_runs):
    """reproduction.md's PP N=4 bullets, verdicts and rerun.md on DIAL, TarMAC and Comm-OA, trained from the start to
    300,000 steps: DIAL's run on an AVX2 machine (its stored 100,000-step run records none); DIAL minus MADDPG and TarMAC
    minus MADDPG contain zero and reach past the equivalence margin on the side of a gain (claim 5's two parts
    inconclusive), Comm-OA minus MADDPG past it on both sides (claim 1 on PP N=4 inconclusive), IS minus each contains
    zero (claim 8's parts), every one judged at 300,000 steps by the verdict table; IS minus Comm-OA excluded zero at
    200,000 steps, the others did not; TarMAC's mean a hair above IS's; the jobs' times against their dry-run prices."""
    from is_core.experiments import table1_weights
    from is_core.train import reference_returns
    import json

    assert PP_N4_300K_FROM_START == ("DIAL", "TarMAC", "Comm-OA")
    run = PP_N4_FROM_START_RUNS["DIAL"]
    record = {r: json.loads((BOOK / "results" / r / "config.json").read_text()).get("machine") for r in (run, run.replace("300000", "100000"))}
    assert record[run]["cpu_capability"] == "AVX2" and record[run.replace("300000", "100000")] is None
    rerun = " ".join((BOOK / "rerun.md").read_text().split())
    assert ("So did PP $N=4$'s DIAL, trained from the start to 300,000 steps on 2026-12-24 and 2026-12-25 on a machine whose kernels "
            "run AVX2 (its `config.json` records it): its first 100,000 steps repeat every logged number of the stored 100,000-step run, "
            "all five seeds") in rerun
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    ref = reference_returns("PP-N4-v0")
    margin = report.margin_of("PP-N4-v0", {"PP-N4-v0": ref})
    assert f"margin of $\\pm {margin:.1f}$" in text

    def diff(a, b, steps=None):
        runs = short_runs if steps is None else short_runs[short_runs["step"] <= steps]
        return report.difference_ci(*report.final_pair(runs, "PP-N4-v0", a, b)[:2])

    for lab in ("DIAL", "TarMAC"):  # past the margin on the side of a gain only
        m, lo, hi = diff(lab, "MADDPG")
        assert lo < 0 < hi and hi > margin > -lo and m > 0
    m, lo, hi = diff("Comm-OA", "MADDPG")
    assert -lo > margin and hi > margin
    assert all(diff("IS", lab)[1] < 0 < diff("IS", lab)[2] for lab in PP_N4_300K_FROM_START)
    assert diff("IS", "Comm-OA", 200_000)[1] > 0 and all(diff("IS", lab, 200_000)[1] < 0 for lab in ("DIAL", "TarMAC"))
    # why IS minus Comm-OA excluded zero at 200,000 steps: four late seeds, one still at random actions' level there
    comm = pp_n4_longest(short_runs, "Comm-OA", PP_N4_FROM_START_RUNS["Comm-OA"])
    at200 = report.final_per_seed(comm.d[comm.d["step"] <= 200_000], "PP-N4-v0", "Comm-OA")
    assert sum(k > 135_000 for k in first_past_30(comm.curves).values()) == 4 and abs(at200[1] - ref["random"]) < 0.5
    assert (f"four of Comm-OA's seeds first passed a return of 30 after 135,000 steps, and its seed 1 was still at random "
            f"actions' level at 200,000, with a final performance of {at200[1]:.1f})") in text
    # intro.md: "none told apart from another", every pair of the five stored at 300,000 steps
    from itertools import combinations

    assert all(diff(a, b)[1] < 0 < diff(a, b)[2] for a, b in combinations(PP_N4_PAST_100K, 2))
    intro = " ".join((BOOK / "intro.md").read_text().split())
    assert "beside IS's 214.1 [163.6, 264.6] and MADDPG's 164.8 [114.3, 215.3], none told apart from another (ATOC is stored" in intro
    assert ("intervals that contain zero and reach past the margin on the side of a gain, so both parts stay *inconclusive*" in text
            and "an interval that reaches past the margin on both sides, so claim 1 on PP $N=4$ stays *inconclusive*" in text)
    x = {lab: report.final_per_seed(report.one_run_per_seed(short_runs[short_runs["env"] == "PP-N4-v0"]), "PP-N4-v0", lab).mean()
         for lab in ("TarMAC", "IS")}
    assert f"(TarMAC's mean {x['TarMAC'] - x['IS']:.2f} above IS's)" in text
    pp3 = short_runs[short_runs["env"].isin(["PP-N3-v0", "PP-N3-PO-v0"])]
    v = report.verdict_table(short_runs, table1_weights(BOOK / "results", pp3, 5), 3,
                             {e: reference_returns(e) for e in short_runs["env"].unique()})
    judged = [f"{lab} minus MADDPG" for lab in PP_N4_300K_FROM_START] + [f"IS minus {lab}" for lab in PP_N4_300K_FROM_START]
    rows = v[(v["setting"] == "PP-N4-v0") & v["comparison"].isin(judged)]
    assert len(rows) == 6 and rows["budget"].str.startswith("300,000 steps").all() and rows["effect"].str.endswith("(inconclusive)").all()
    assert set(rows[rows["comparison"] == "Comm-OA minus MADDPG"]["#"]) == {1}
    ratios = {}
    for lab in PP_N4_300K_FROM_START:  # trained from the start: the whole logged time
        price = PP_N4_FROM_START_PRICE_H[lab]
        g = pp_n4_longest(short_runs, lab, PP_N4_FROM_START_RUNS[lab]).g
        ratios[lab] = g[g["step"] == 300_000]["wall_time_s"].max() / 3600 / price
    assert (f"DIAL 3.0 h, TarMAC 3.6 h, Comm-OA 2.4 h, ATOC 5.7 h; DIAL's took {ratios['DIAL']:.2f}x its price, TarMAC's "
            f"{ratios['TarMAC']:.2f}x and Comm-OA's {ratios['Comm-OA']:.2f}x") in text
    r = pp_n4_longest(short_runs, "DIAL", run)
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert f"DIAL {report.quote(r.x)} (final performance {r.x.min():.1f} to {r.x.max():.1f}, {r.share:.2f} of the way), every one of its seeds far above random actions" in fig3


def test_the_pages_quote_pp_n4_is_stored_100k_run_beside_its_200k_replicate(short_runs):
    """The pages read PP N=4's IS from its 200,000-step run and also say what the stored 100,000-step run
    (its replicate, its own folder, read nowhere else) gave at 50,000 and 100,000 steps, and its interval
    against Comm-OA at 100,000 steps."""
    d = short_runs[short_runs["env"] == "PP-N4-v0"]
    stored = d[d["run"] == PP_N4_IS_100K]
    at50 = report.quote(report.final_per_seed(stored[stored["step"] <= 50_000], "PP-N4-v0", "IS"))
    at100 = report.quote(report.final_per_seed(stored, "PP-N4-v0", "IS"))
    comm = report.one_run_per_seed(d[(d["label"] == "Comm-OA") & (d["step"] <= 100_000)])  # at the steps both reached
    versus = report.quote_difference(report.final_per_seed(stored, "PP-N4-v0", "IS"), report.final_per_seed(comm, "PP-N4-v0", "Comm-OA"))
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"the stored run, continued from the 50,000-step one, gave {at50} at 50,000 steps and {at100} at 100,000" in repro
    assert f"the stored 100,000-step run gave {at50})" in repro  # Fig. 4's bullet
    assert f"and at 100,000 with the stored 100,000-step run of IS, the replicate, {versus}; the others did not at any budget)" in repro
    # and IS against MADDPG's stored replicate at 100,000 steps
    longest = report.one_run_per_seed(d[d["label"] == "IS"])
    is100 = report.final_per_seed(longest[longest["step"] <= 100_000], "PP-N4-v0", "IS")
    old = report.final_per_seed(d[d["run"] == PP_N4_MADDPG_100K], "PP-N4-v0", "MADDPG")
    assert f"{report.quote_difference(is100, old)} with MADDPG's stored replicate)" in repro
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert f"IS's {at50} and {at100})" in fig3
    fig4 = " ".join((BOOK / "experiments" / "fig4.md").read_text().split())
    assert f"that run gave {at50} and {at100})" in fig4


def test_the_pages_quote_pp_n4_maddpgs_stored_100k_run_beside_its_200k_replicate(short_runs):
    """The pages read PP N=4's MADDPG from its 200,000-step run and also say what the stored 100,000-step run
    (its replicate, continued from the stored 50,000-step one) gave at 50,000 and 100,000 steps, and claim 1's
    and claim 5's differences against it at 100,000 steps, the verdicts that replicate turned."""
    d = short_runs[short_runs["env"] == "PP-N4-v0"]
    from is_core.experiments import longest_run

    assert longest_run(d, "MADDPG").loc["PP-N4-v0"] == PP_N4_MADDPG_300K
    stored = d[d["run"] == PP_N4_MADDPG_100K]
    first = d[(d["run"] == PP_N4_MADDPG_50K)].set_index(["seed", "step"])["eval_return"]
    assert (stored[stored["step"] <= 50_000].set_index(["seed", "step"])["eval_return"] == first).all()  # continued, so the same
    at50 = report.quote(report.final_per_seed(stored[stored["step"] <= 50_000], "PP-N4-v0", "MADDPG"))
    at100 = report.quote(report.final_per_seed(stored, "PP-N4-v0", "MADDPG"))
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"the stored run, continued from the 50,000-step one, gave {at50} at 50,000 steps and {at100} at 100,000. IS's seeds" in repro
    longest = report.one_run_per_seed(d)
    longest = longest[longest["step"] <= 100_000]
    stored_final = report.final_per_seed(stored, "PP-N4-v0", "MADDPG")
    versus = [report.quote_difference(report.final_per_seed(longest, "PP-N4-v0", lab), stored_final) for lab in ("Comm-OA", "DIAL", "TarMAC")]
    assert (f"With the stored 100,000-step run of MADDPG, its replicate, the three were {versus[0]}, {versus[1]} and {versus[2]}, "
            "inside the margin") in repro
    fig3 = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert f"(MADDPG's gave {at50} at 50,000 steps and {at100} at 100,000, IS's" in fig3
    fig4 = " ".join((BOOK / "experiments" / "fig4.md").read_text().split())
    assert f"a replicate of the stored runs, which gave {at50} and {at100})" in fig4


def test_the_rerun_page_quotes_pp_n4_is_shards_as_their_folders_logged_them(short_runs):
    """book/rerun.md's seed-shards paragraph: PP N=4 IS's 200,000-step shards' job times (from the sweep's
    log) within 1.000-1.025x of the training wall time each shard logged, and the 100,000-step numbers of
    the stored run and of the shards' replicate."""
    from is_core.runs import load_metrics
    from is_core.shards import shard_seeds

    run = BOOK / "results" / PP_N4_IS_200K
    metrics = load_metrics(run)
    walls = [metrics[(metrics["seed"] == min(part)) & (metrics["step"] == 200_000)]["wall_time_s"].iloc[0] for part in shard_seeds(run)]
    text = " ".join((BOOK / "rerun.md").read_text().split())
    jobs = (7_415, 5_399)
    assert all(1.0 <= j / w <= 1.025 for j, w in zip(jobs, walls)), (jobs, walls)
    assert f"{jobs[0]:,} s and {jobs[1]:,} s against 2.01 h and 1.34 h" in text
    d = short_runs[short_runs["env"] == "PP-N4-v0"]
    stored = report.quote(report.final_per_seed(d[d["run"] == PP_N4_IS_100K], "PP-N4-v0", "IS"))
    merged = d[(d["run"] == PP_N4_IS_200K) & (d["step"] <= 100_000)]
    assert f"whose 5-seed final performance there, {stored}, the shards' {report.quote(report.final_per_seed(merged, 'PP-N4-v0', 'IS'))} replaced" in text


def test_the_rerun_page_quotes_where_pp_n4_maddpgs_retrain_parts_from_its_stored_run(short_runs):
    """book/rerun.md: PP N=4's MADDPG retrained from the start to 200,000 steps logs the stored 100,000-step run's
    numbers up to the warm-up's end, and parts at the first gradient steps (seed 1's critic loss at 10,000 steps)."""
    from is_core.runs import load_metrics

    new = load_metrics(BOOK / "results" / PP_N4_MADDPG_200K).set_index(["seed", "step"])
    old = load_metrics(BOOK / "results" / PP_N4_MADDPG_100K).set_index(["seed", "step"])
    warm = [k for k in old.index if k[1] < 10_000]
    assert new.loc[warm, ["eval_return", "train_return"]].equals(old.loc[warm, ["eval_return", "train_return"]])
    pre = (new.loc[warm, "pre_tanh_abs"] - old.loc[warm, "pre_tanh_abs"]).abs()
    text = " ".join((BOOK / "rerun.md").read_text().split())
    assert 0 < pre.max() < 1e-8 and f"(by up to {pre.max():.1e}, seed 0: {new.loc[warm[0], 'pre_tanh_abs']:.8f} both to eight digits)" in text
    assert f"{old.loc[warm[0], 'pre_tanh_abs']:.8f}" == f"{new.loc[warm[0], 'pre_tanh_abs']:.8f}"
    a, b = new.loc[(1, 10_000), "critic_loss"], old.loc[(1, 10_000), "critic_loss"]
    assert f"{a:.6f}" != f"{b:.6f}"
    assert f"seed 1's critic loss reads {a:.6f} against the stored {b:.6f}" in text
    import json

    machine = json.loads((BOOK / "results" / PP_N4_MADDPG_200K / "config.json").read_text())["machine"]
    assert machine["cpu_capability"] == "AVX2" and "whose torch kernels run AVX2" in text
    d = short_runs[short_runs["env"] == "PP-N4-v0"]
    q = [report.quote(report.final_per_seed(d[(d["run"] == r) & (d["step"] <= 100_000)], "PP-N4-v0", "MADDPG"))
         for r in (PP_N4_MADDPG_200K, PP_N4_MADDPG_100K)]
    assert f"(final performance {q[0]} retrained against {q[1]} stored" in text


def test_the_pp_n4_bullets_give_the_lower_ends_that_round_to_zero(short_runs):
    """Where a quoted interval's lower end rounds to 0.0, the prose gives it to two decimals (it decides whether
    the interval lies above zero): ATOC and IS with H=3 minus MADDPG at 50,000 steps, MADDPG from its 200,000-step run."""
    d = report.one_run_per_seed(short_runs[short_runs["env"] == "PP-N4-v0"])
    d = d[d["step"] <= 50_000]
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    for lab, quoted in (("ATOC", "1.3 [0.0, 2.5] against MADDPG's replicate, its lower end {lo:.2f}"),
                        ("IS (H=3)", "1.4 [0.0, 2.8] at 50,000, its lower end {lo:.2f}, above zero there")):
        a, b, _ = report.final_pair(d, "PP-N4-v0", lab, "MADDPG")
        _, lo, _ = report.difference_ci(a, b)
        assert 0 < lo < 0.05 and quoted.format(lo=lo) in repro


def test_the_pp_n4_verdicts_bullet_quotes_atoc_against_maddpg_between_the_stored_50k_runs(short_runs):
    """Claim 5 was reproduced at 50,000 steps between the stored runs of ATOC and MADDPG (ATOC's since retrained)."""
    d = short_runs[short_runs["env"] == "PP-N4-v0"]
    atoc = report.final_per_seed(d[d["run"] == "PP-N4-v0__atoc__50000steps__seeds0-1-2-3-4__short"], "PP-N4-v0", "ATOC")
    maddpg = report.final_per_seed(d[d["run"] == PP_N4_MADDPG_50K], "PP-N4-v0", "MADDPG")
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert f"the stored 50,000-step run gave {report.quote_difference(atoc, maddpg)} against the stored MADDPG run" in repro



def test_the_performance_page_quotes_pp_n4s_300k_continuations_cpu_seconds():
    """book/performance.md: the CPU seconds of PP N=4's MADDPG from the start to 200,000 steps and of its and IS's
    shards' continuations to 300,000 (each process's cpu_time_s at its last step, less that at 200,000), and their
    ratios to the dry run's prices (quoted with them)."""
    from is_core.runs import load_metrics
    from is_core.shards import shard_seeds

    def cpu(run, seed, start=None):
        m = load_metrics(BOOK / "results" / run)
        m = m[m["seed"] == seed].set_index("step")["cpu_time_s"]
        return m[m.index.max()] - (m[start] if start else 0.0)

    text = " ".join((BOOK / "performance.md").read_text().split())
    from_start, cont = cpu(PP_N4_MADDPG_200K, 0), cpu(PP_N4_MADDPG_300K, 0, 200_000)
    shards = [cpu(PP_N4_IS_300K, min(part), 200_000) for part in shard_seeds(BOOK / "results" / PP_N4_IS_300K)]
    assert (f"to 200,000 steps in {from_start:,.0f} CPU seconds against a price of 1.73 h ({from_start / 3600 / 1.73:.2f}x), its "
            f"continuation to 300,000 steps (`short-300k`) took {cont:,.0f} CPU seconds against 0.83 h, priced high "
            f"({cont / 3600 / 0.83:.2f}x)") in text
    assert (f"took {shards[0]:,.0f} and {shards[1]:,.0f} CPU seconds against 0.99 h and 0.66 h ({shards[0] / 3600 / 0.99:.2f}x and "
            f"{shards[1] / 3600 / 0.66:.2f}x;") in text


def test_the_table1_pages_quote_each_cases_policies_on_the_other_task_and_their_messages_drops():
    """Table 1's beyond-the-paper paragraph (and the reproduction page's Table 1 bullet): the two stored IS runs at
    TABLE1_STEPS (200,000 steps) played on both tasks (is_core.analysis.cross_evaluation) and with their messages zeroed or shuffled, 10 evaluation
    episodes per seed as the Table 1 notebook plays them."""
    from is_core import analysis

    envs = ["PP-N3-v0", "PP-N3-PO-v0"]
    runs = [TABLE1_IS[e] for e in envs]

    def q(m, lo, hi):
        return f"{m:.1f} [{lo:.1f}, {hi:.1f}]"

    cross = analysis.cross_summary(analysis.cross_evaluation(BOOK / "results", runs, envs, 10)).set_index(["trained_on", "evaluated_on"])
    cross = cross.drop(columns="settings")
    c = {k: q(*cross.loc[k, ["mean", "low", "high"]]) for k in cross.index}
    ablated = analysis.message_ablation(BOOK / "results", runs, 10)
    drops = analysis.ablation_summary(ablated).set_index(["env", "variant"])
    d = {k: q(*drops.loc[k, ["drop", "low", "high"]]) for k in drops.index}
    table1 = (BOOK / "experiments" / "table1.md").read_text()
    assert (f"the fully observable ones fall from {c['PP-N3-v0', 'PP-N3-v0']} on their own task to {c['PP-N3-v0', 'PP-N3-PO-v0']}, "
            f"and the partially observable ones from {c['PP-N3-PO-v0', 'PP-N3-PO-v0']} to {c['PP-N3-PO-v0', 'PP-N3-v0']} when they see everything") in table1
    # neither case's policies keep their return on the other's task: each falls below half of it
    assert all(cross.loc[(a, b), "mean"] < 0.5 * cross.loc[(a, a), "mean"] for a, b in (envs, envs[::-1]))
    assert (f"zeroing the messages costs {d['PP-N3-v0', 'zeroed']} fully and {d['PP-N3-PO-v0', 'zeroed']} partially observable, "
            f"shuffling them between senders {d['PP-N3-v0', 'shuffled']} and {d['PP-N3-PO-v0', 'shuffled']}, both intervals above zero "
            "fully observable and neither partially observable") in table1
    variants = [("PP-N3-v0", v) for v in ("zeroed", "shuffled")], [("PP-N3-PO-v0", v) for v in ("zeroed", "shuffled")]
    assert drops.loc[variants[0], "low"].gt(0).all() and drops.loc[variants[1], "low"].lt(0).all()
    # "the two cases are not told apart": the partially minus the fully observable drop (Welch, over seeds) contains zero
    for v in ("zeroed", "shuffled"):
        po, fo = (ablated[(ablated["env"] == e) & (ablated["variant"] == v)]["drop"] for e in envs[::-1])
        _, lo, hi = report.difference_ci(po, fo)
        assert lo < 0 < hi, v
    # the sensing-range sweep: the partially observable policies peak at their own range, the fully observable ones rise with it
    sweep = analysis.sensing_range_sweep(BOOK / "results", runs, "PP-N3-v0", [0.001, 0.25, 0.5, 0.75, 1.0, 5.0], 10)
    r = {(t, x): q(m, lo, hi) for t, x, m, lo, hi in sweep[["trained_on", "sensor_range", "mean", "low", "high"]].itertuples(index=False)}
    assert r["PP-N3-PO-v0", 0.5] == c["PP-N3-PO-v0", "PP-N3-PO-v0"] and r["PP-N3-v0", 5.0] == c["PP-N3-v0", "PP-N3-v0"]
    assert (f"they return {r['PP-N3-PO-v0', 0.001]} when they see only their own position (a range of 0.001) and {r['PP-N3-PO-v0', 0.25]} "
            f"at a range of 0.25, below random actions' 9.2, and fall again past their own range, to {r['PP-N3-PO-v0', 0.75]} at 0.75 and "
            f"{r['PP-N3-PO-v0', 1.0]} at 1.0") in table1
    assert (f"The fully observable ones rise with the range, from {r['PP-N3-v0', 0.001]} to {r['PP-N3-v0', 0.5]} at 0.5, "
            f"{r['PP-N3-v0', 0.75]} at 0.75 and {r['PP-N3-v0', 1.0]} at 1.0") in table1
    po, fo = (sweep[sweep["trained_on"] == e].set_index("sensor_range")["mean"] for e in envs[::-1])
    assert po.idxmax() == 0.5 and fo.is_monotonic_increasing and po[[0.001, 0.25]].lt(9.2).all()
    from is_core.train import reference_returns
    heuristic = {r: round(reference_returns("PP-N3-v0", settings={"sensor_range": r})["heuristic"], 1) for r in (0.5, 5.0)}
    assert heuristic == {0.5: 106.1, 5.0: 152.4} and heuristic[0.5] < po[0.5]
    assert f"does worse there ({heuristic[0.5]} against {heuristic[5.0]})" in table1
    assert po[0.5] > fo[5.0]
    repro = (BOOK / "reproduction.md").read_text()
    assert (f"the fully observable ones ending at {c['PP-N3-v0', 'PP-N3-PO-v0']} when far entities read $(0, 0)$ and the partially "
            f"observable ones at {c['PP-N3-PO-v0', 'PP-N3-v0']} when they see everything") in repro


def test_the_pp_n2_200k_bullet_ranks_the_six_as_the_stored_runs_do(short_runs):
    """"ATOC has the highest mean, above the heuristic's, and IS the second" (PP N=2 at 200,000 steps), and "every
    interval contains zero" over the nine differences the bullet quotes."""
    from is_core.train import reference_returns

    short_runs = upto(short_runs, 200_000)  # the bullet's budget, the schemes of AT_300K read there
    means = {lab: report.final_per_seed(short_runs, "PP-N2-v0", lab).mean() for lab in PP_N2_200K}
    order = sorted(means, key=means.get, reverse=True)
    assert order[:2] == ["ATOC", "IS"] and means["ATOC"] > reference_returns("PP-N2-v0")["heuristic"]
    assert all(report.final_pair(short_runs, "PP-N2-v0", *q[2:])[2] == 200_000 for q in PP_N2_DIFFS_200K)
    assert all(lo < 0 < hi for q in PP_N2_DIFFS_200K for _, lo, hi in [report.difference_ci(*quoted_values(short_runs, q))])
    text = " ".join((BOOK / "reproduction.md").read_text().split())
    assert "at twice the budget every interval contains zero, ATOC has the highest mean, above the heuristic's, and IS the second," in text


def test_the_pp_n2_300k_bullet_quotes_all_six_and_their_verdicts(short_runs):
    """book/reproduction.md's PP N=2 300,000-step bullet: all six with their seeds' final performances and where they
    were at 200,000 steps, every mean above the heuristic (and the intervals of ATOC, MADDPG, IS and TarMAC), ATOC the
    highest mean and IS the second, every difference the rule makes there containing zero (Comm-OA's likeness wider than
    its margin), and IS's seeds at 200,000 and 300,000 steps beside the authors' one seed (45 and 92)."""
    from is_core.train import reference_returns

    assert AT_300K["PP-N2-v0"] == SIX
    text = (BOOK / "reproduction.md").read_text()
    bullet = next(line for line in text.splitlines() if line.startswith("  - *At 300,000 steps all six are past the heuristic.*"))
    heuristic = reference_returns("PP-N2-v0")["heuristic"]
    x = {lab: report.final_per_seed(short_runs, "PP-N2-v0", lab) for lab in SIX}
    assert {report.final_pair(short_runs, "PP-N2-v0", lab, "MADDPG")[2] for lab in SIX[1:]} == {300_000}
    for lab, v in x.items():
        at200 = quoted_values(short_runs, ("final@", "PP-N2-v0", lab, 200_000))[0].mean()
        lead = "MADDPG ends at" if lab == "MADDPG" else f"{lab} at"
        seeds = ", ".join(f"{s:.1f}" for s in v[:-1]) + f" and {v[-1]:.1f}"
        assert f"{lead} {report.quote(v)} ({'final performance ' if lab == 'MADDPG' else ''}{seeds}), up from {at200:.1f}" in bullet
    assert all(v.mean() > heuristic for v in x.values()) and f"every mean above the heuristic's {heuristic:.1f}" in bullet
    above = [lab for lab in ("ATOC", "MADDPG", "IS", "TarMAC", "DIAL", "Comm-OA") if mean_ci95(list(x[lab]))[1] > heuristic]
    assert above == ["ATOC", "MADDPG", "IS", "TarMAC"] and "(ATOC's, MADDPG's, IS's and TarMAC's intervals too)" in bullet
    order = sorted(x, key=lambda lab: x[lab].mean(), reverse=True)
    assert order[:2] == ["ATOC", "IS"] and "ATOC has the highest mean and IS the second" in bullet
    diffs = [report.difference_ci(*quoted_values(short_runs, q)) for q in PP_N2_300K_QUOTES if q[0] == "diff"]
    assert len(diffs) == 9 and all(lo < 0 < hi for _, lo, hi in diffs) and "every interval contains zero" in bullet
    from itertools import combinations

    apart = [(a, b) for a, b in combinations(SIX, 2)
             if not (lambda ci: ci[1] < 0 < ci[2])(report.difference_ci(*report.final_pair(short_runs, "PP-N2-v0", a, b)[:2]))]
    assert apart == [("TarMAC", "ATOC")]  # the one pair of the fifteen told apart, a pair no claim compares
    atoc_tarmac = quoted_text(short_runs, ("diff", "PP-N2-v0", "ATOC", "TarMAC"))
    assert f"(of the pairs the rule does not compare, ATOC minus TarMAC, {atoc_tarmac}, is the one whose interval excludes it)" in bullet
    _, lo, hi = report.difference_ci(*quoted_values(short_runs, ("diff", "PP-N2-v0", "Comm-OA", "MADDPG")))
    margin = report.margin_of("PP-N2-v0", {"PP-N2-v0": reference_returns("PP-N2-v0")})
    assert (hi - lo) / 2 > margin and f"its interval far wider than the margin of $\\pm {margin:.1f}$" in bullet
    d = report.one_run_per_seed(short_runs[(short_runs["env"] == "PP-N2-v0") & (short_runs["label"] == "IS")])
    at = {st: d[d["step"] == st]["eval_return"] for st in (200_000, 300_000)}
    assert len(at[300_000]) == 5 and at[300_000].min() > 92 > 45 < at[200_000].min()
    assert (f"evaluated at {at[200_000].min():.1f} to {at[200_000].max():.1f} at 200,000 steps and at {at[300_000].min():.1f} to "
            f"{at[300_000].max():.1f} at 300,000 (one evaluation each, as theirs is)") in bullet
    assert "test return of 45 at 200,000 steps and 92 at 300,000" in bullet
    assert at[200_000].min() - 45 > at[300_000].max() - 92  # "by less than at 200,000"
    short = " ".join((BOOK / "short_budget.md").read_text().split())
    assert (f"`short`'s IS evaluates at {at[200_000].min():.1f} to {at[200_000].max():.1f} on its five seeds at 200,000 steps and at "
            f"{at[300_000].min():.1f} to {at[300_000].max():.1f} at 300,000, where that seed of theirs is at 92, and ends at "
            f"{report.quote(x['IS'])}, above the heuristic's {heuristic:.1f}: still ahead of the authors' code at 300,000 steps, by less "
            f"than at 200,000.") in short
    verdicts = next(line for line in text.splitlines() if line.startswith("  - *Verdicts, at 300,000 steps.*"))
    assert "Every comparison the rule makes on this setting stays *inconclusive*" in verdicts


def test_the_fig3_pages_third_figure_draws_pp_n2_at_300k_and_pp_n3_at_200k(short_runs):
    """fig3.md's sentence on the third figure (each scheme at its longest run): all six schemes of PP N=2 at 300,000 steps
    and of PP N=3 at 200,000, where every difference the rule makes on each (each scheme minus MADDPG, IS minus each) is
    judged, as read from the stored runs."""
    assert AT_300K["PP-N2-v0"] == AT_200K["PP-N3-v0"] == SIX and not AT_300K["PP-N3-v0"]
    text = " ".join((BOOK / "experiments" / "fig3.md").read_text().split())
    assert "on PP $N=2$ all six schemes at 300,000 steps, on PP $N=3$ all six schemes at 200,000 steps," in text
    pairs = [(a, "MADDPG") for a in SIX if a != "MADDPG"] + [("IS", b) for b in SIX if b not in ("IS", "MADDPG")]
    assert {env: {report.final_pair(short_runs, env, *pair)[2] for pair in pairs} for env in AT_200K} == {
        "PP-N2-v0": {300_000}, "PP-N3-v0": {200_000}}
    assert "(on PP $N=2$ 300,000, on PP $N=3$ 200,000;" in text


def test_the_pp_n3_200k_bullet_quotes_all_six_and_their_verdicts(short_runs):
    """book/reproduction.md's PP N=3 200,000-step bullet: all six with their seeds' final performances, below the
    heuristic (one seed of DIAL and two each of Comm-OA, ATOC and IS above it), ATOC the highest mean and IS the second; DIAL, TarMAC and
    Comm-OA minus MADDPG contain zero (claims 2 and 3 inconclusive, and claim 1 too, its interval wider than the
    margin); ATOC and IS minus MADDPG are above zero, as at 100,000 steps (claim 4 shown there); IS minus each
    communication baseline contains zero (claim 7 inconclusive)."""
    from is_core.train import reference_returns

    labels = AT_200K["PP-N3-v0"]
    assert labels == SIX, "the bullet quotes all six at 200,000 steps"
    short_runs = upto(short_runs, 200_000)  # the bullet's budget, whichever longer runs land (AT_300K)
    text = (BOOK / "reproduction.md").read_text()
    bullet = next(line for line in text.splitlines() if line.startswith("  - *At 200,000 steps (all six).*"))
    heuristic = reference_returns("PP-N3-v0")["heuristic"]
    at200 = {lab: report.final_per_seed(short_runs, "PP-N3-v0", lab) for lab in labels}
    for lab, x in at200.items():
        assert x.mean() < heuristic, (lab, x.mean())
        at100 = quoted_values(short_runs, ("final@", "PP-N3-v0", lab, 100_000))[0].mean()
        assert f"{lab} {report.quote(x)} (" + ", ".join(f"{v:.1f}" for v in x) + f"), up from {at100:.1f}" in bullet
    assert f"all six still rising and below the heuristic's {heuristic:.1f}" in bullet
    above = {lab: int((x > heuristic).sum()) for lab, x in at200.items()}
    assert above == {"MADDPG": 0, "DIAL": 1, "TarMAC": 0, "Comm-OA": 2, "ATOC": 2, "IS": 2}
    assert "one of DIAL's seeds and two each of Comm-OA's, ATOC's and IS's end above it" in bullet
    order = sorted(at200, key=lambda lab: at200[lab].mean(), reverse=True)
    assert order[:2] == ["ATOC", "IS"] and "ATOC has the highest mean, IS the second." in bullet
    margin = report.margin_of("PP-N3-v0", {"PP-N3-v0": reference_returns("PP-N3-v0")})
    ci = {q[2:]: report.difference_ci(*quoted_values(short_runs, q)) for q in diffs_200k("PP-N3-v0")}
    assert {report.final_pair(short_runs, "PP-N3-v0", *pair)[2] for pair in ci} == {200_000}
    for pair in (("DIAL", "MADDPG"), ("TarMAC", "MADDPG"), ("Comm-OA", "MADDPG")):
        _, lo, hi = ci[pair]
        assert lo < 0 < hi and hi - lo > 2 * margin, pair
    assert "DIAL's lead over MADDPG (claim 2) is *inconclusive* at 200,000 steps as at 100,000" in bullet
    tarmac = report.quote_difference(*quoted_values(short_runs, ("diff", "PP-N3-v0", "TarMAC", "MADDPG")))
    assert f"and so is TarMAC's (claim 3), {tarmac}." in bullet
    assert f"wider than the margin of $\\pm {margin:.1f}$, so claim 1 on PP $N=3$ stays *inconclusive* at 200,000 steps" in bullet
    for lab in ("ATOC", "IS"):
        assert ci[lab, "MADDPG"][1] > 0, lab
        at100 = report.quote_difference(*quoted_values(short_runs, ("diff@", "PP-N3-v0", lab, "MADDPG", 100_000)))
        assert f"above zero as at 100,000 steps ({at100})" in bullet
    assert "ATOC's lead over MADDPG (claim 4) holds at twice the budget, and PP $N=3$ stays the one setting that shows it" in bullet
    assert all(ci["IS", b][1] < 0 < ci["IS", b][2] for b in labels if b not in ("IS", "MADDPG"))
    assert "IS outperforms MADDPG and is not told apart from the communication baselines, and claim 7 stays *inconclusive*." in bullet
    assert "All six were trained from the start on 2026-12-24" in bullet


def test_the_table1_pages_quote_the_gap_between_the_two_cases_for_maddpg_and_is(table1_runs):
    """Beyond the paper: MADDPG (no messages) on both Table 1 tasks (the table1-maddpg experiment) ends higher partially
    observable too, as IS does; the gaps (report.observability_table, raw and normalised between each task's own
    references) and IS's lead over MADDPG on each task at TABLE1_STEPS (200,000 steps), and the same at 100,000 steps
    (the evaluations up to there: every one of the four 200,000-step runs repeats its 100,000-step run there), as the
    Table 1, reproduction and beyond-the-paper pages quote them."""
    from is_core.report import observability_table
    from is_core.train import reference_returns

    envs = ["PP-N3-v0", "PP-N3-PO-v0"]
    refs = {e: reference_returns(e) for e in envs}
    t = observability_table(table1_runs, ["MADDPG", "IS"], *envs, references=refs).set_index("scheme")
    assert TABLE1_STEPS == 200_000 and (t["steps"] == TABLE1_STEPS).all() and (t["seeds"] == 5).all() and (t["low"] > 0).all()  # both gaps above zero
    m, i = t.loc["MADDPG"], t.loc["IS"]
    lead = {e: report.final_pair(table1_runs, e, "IS", "MADDPG") for e in envs}
    assert all(steps == 200_000 for *_, steps in lead.values())
    table1 = " ".join((BOOK / "experiments" / "table1.md").read_text().split())
    assert (f"ends higher partially observable too: {m['partially observable']} against {m['fully observable']} fully observable at 200,000 steps, "
            f"partially minus fully {m['partially minus fully']}, beside IS's {i['partially minus fully']} (with each task's return normalised "
            f"between its random actions and its own heuristic, {m['normalised, partially minus fully']} and {i['normalised, partially minus fully']};") in table1
    q = {e: report.quote_difference(*lead[e][:2]) for e in envs}
    (dp, lp, hp), (df, lf, hf) = (report.difference_ci(*lead[e][:2]) for e in envs[::-1])
    assert lf > 0 and lp < 0 < hp and dp < df  # the partially observable lead the smaller, its interval containing zero
    assert (f"IS is ahead of MADDPG by {q['PP-N3-v0']} fully and {q['PP-N3-PO-v0']} partially observable, so these runs do not show "
            "the larger lead when partially observable") in table1
    assert abs(df - dp) < min(hp - lp, hf - lf) / 2 and f"the two leads differ by {abs(df - dp):.1f}, less than half the width" in table1
    assert float(m["partially observable"].split()[0]) > round(reference_returns("PP-N3-PO-v0")["heuristic"], 1) == 106.1  # "past its heuristic's 106.1"
    trend = report.trend_table(table1_runs, envs=envs)
    assert len(trend) == 4 and (trend["steps"] == 200_000).all() and (trend["trend"] == "rising").all()
    assert "All four runs are still rising at 200,000 steps." in table1
    # at 100,000 steps
    d100 = table1_runs[table1_runs["step"] <= 100_000]
    t100 = observability_table(d100, ["MADDPG", "IS"], *envs, references=refs).set_index("scheme")
    assert (t100["steps"] == 100_000).all() and (t100["low"] > 0).all()
    m1, i1 = t100.loc["MADDPG"], t100.loc["IS"]
    lead1 = {e: report.quote_difference(*report.final_pair(d100, e, "IS", "MADDPG")[:2]) for e in envs}
    assert all(report.difference_ci(*report.final_pair(d100, e, "IS", "MADDPG")[:2])[1] > 0 for e in envs)
    assert (f"there MADDPG ended at {m1['partially observable']} partially against {m1['fully observable']} fully observable, a gap of "
            f"{m1['partially minus fully']} beside IS's {i1['partially minus fully']} (normalised {m1['normalised, partially minus fully']} "
            f"and {i1['normalised, partially minus fully']}), and IS led MADDPG by {lead1['PP-N3-PO-v0']} partially and "
            f"{lead1['PP-N3-v0']} fully observable, both above zero") in table1
    repro = " ".join((BOOK / "reproduction.md").read_text().split())
    assert (f"ends higher partially observable too ({m['partially observable']} against {m['fully observable']}, a gap of "
            f"{m['partially minus fully']} beside IS's {i['partially minus fully']})") in repro
    beyond = " ".join((BOOK / "beyond_the_paper.md").read_text().split())
    assert (f"ends higher partially observable too ({m['partially minus fully']} against IS's {i['partially minus fully']} at 200,000 steps, "
            f"{m1['partially minus fully']} against {i1['partially minus fully']} at 100,000,") in beyond
    # the MADDPG continuation's job time (the sweep log's) against the training wall time its second half logged
    from is_core.runs import load_metrics
    wall = load_metrics(BOOK / "results" / "PP-N3-PO-v0__maddpg__200000steps__seeds0-1-2-3-4__short").groupby("step")["wall_time_s"].max()
    job = 2_243
    assert 0.95 * job < wall[200_000] - wall[100_000] <= job and f"`--profile short-200k`, {job:,} s beside other training" in table1
    # the partially observable IS run's cost, as it logged it
    po = load_metrics(BOOK / "results" / TABLE1_IS["PP-N3-PO-v0"]).groupby("step")[["wall_time_s", "cpu_time_s"]].max().loc[200_000]
    assert (f"resumed once from its 20,000-step checkpoint: {po['wall_time_s']:,.0f} s of logged training wall time, "
            f"{po['cpu_time_s']:,.0f} s of CPU time, beside one other training job, against the dry run's 1.98 h)") in table1


#: per scheme stored at 200,000 steps on PP N=2 and PP N=3 (trained from the start): the seeds whose first 100,000 steps
#: repeat the stored 100,000-step run's every logged number (DIAL's stored 100,000-step run on PP N=2 was trained where
#: torch's kernels ran AVX512, and its seeds 3 and 4 part from the AVX2 runs, book/rerun.md); every one repeats the
#: stored 50,000-step run, all five seeds
REPEATS_100K = {("PP-N2-v0", "MADDPG"): (0, 1, 2, 3, 4), ("PP-N2-v0", "DIAL"): (0, 1, 2), ("PP-N2-v0", "TarMAC"): (0, 1, 2, 3, 4),
                ("PP-N2-v0", "Comm-OA"): (0, 1, 2, 3, 4), ("PP-N2-v0", "ATOC"): (0, 1, 2, 3, 4), ("PP-N2-v0", "IS"): (0, 1, 2, 3, 4),
                ("PP-N3-v0", "MADDPG"): (0, 1, 2, 3, 4), ("PP-N3-v0", "DIAL"): (0, 1, 2, 3, 4),
                ("PP-N3-v0", "Comm-OA"): (0, 1, 2, 3, 4), ("PP-N3-v0", "IS"): (0, 1, 2, 3, 4),
                ("PP-N3-v0", "TarMAC"): (0, 1, 2, 3, 4), ("PP-N3-v0", "ATOC"): (0, 1, 2, 3, 4)}


@pytest.mark.parametrize("env, label", [(e, lab) for e in AT_200K for lab in AT_200K[e]])
def test_the_200k_runs_repeat_the_stored_runs_over_their_first_steps(env, label):
    """The pages say which stored runs each run stored at 200,000 steps on PP N=2 and N=3 repeats: every logged number,
    seed by seed, of the stored 100,000-step run over its first 100,000 steps (all five seeds but PP N=2 DIAL's 3 and 4),
    and of the stored 50,000-step run over its first 50,000 (all five)."""
    from is_core.runs import load_metrics

    timing = ["env_steps_per_s", "wall_time_s", "cpu_time_s"]
    run = runs_200k(env)[label]
    new = load_metrics(BOOK / "results" / run)
    assert new["step"].max() == 200_000
    for steps, seeds in ((100_000, REPEATS_100K[env, label]), (50_000, (0, 1, 2, 3, 4))):
        old = load_metrics(BOOK / "results" / run.replace("__200000steps__", f"__{steps}steps__"))
        assert old["step"].max() == steps
        cols = [c for c in old.columns if c not in timing]  # the stored 50,000-step runs predate the CPU-time column
        cut = new[new["step"] <= steps][cols]
        same = tuple(seed for seed in range(5) if cut[cut["seed"] == seed].reset_index(drop=True).equals(
            old[old["seed"] == seed][cols].reset_index(drop=True)))
        assert same == seeds, f"{label} on {env}: the seeds repeating the stored {steps:,}-step run are {same}"
    if env == "PP-N3-v0":  # book/rerun.md names them (PP N=2's are named in its own sentences)
        assert (f"PP $N=3$'s {listed_names(AT_200K[env])}, trained from the start to 200,000 steps on 2026-12-24 on an AVX2 machine, repeat"
                in (BOOK / "rerun.md").read_text())
