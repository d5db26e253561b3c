"""Non-parametric tests for comparing segmentation models (scipy), with degenerate cases defined.

Every result is a plain dict (JSON-able) that reports ``n``. The degenerate cases that make scipy
raise or return NaN have a defined answer, with a ``note`` key saying which rule applied:

- no variation at all (every value identical, or every paired difference zero): the groups cannot
  be told apart, so the statistic is 0 and p = 1 ("all values identical" / "all differences zero");
- too few observations for the test (an empty group, fewer than 2 blocks for Friedman, fewer than
  one non-zero difference for Wilcoxon): statistic and p are ``None`` ("too few observations").
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from itertools import combinations

import numpy as np
from scipy import stats as st


def _clean(values: Sequence[float]) -> np.ndarray:
    a = np.asarray(values, dtype=float).ravel()
    return a[np.isfinite(a)]


def _num(x: float) -> float | None:
    return None if x is None or not np.isfinite(x) else float(x)


def kruskal(groups: Mapping[str, Sequence[float]]) -> dict:
    """Kruskal-Wallis H-test across independent groups (NaNs dropped) -> {H, p, n, n_groups}.

    ``n`` is the total number of observations, ``n_per_group`` the count per group.
    """
    data = {k: _clean(v) for k, v in groups.items()}
    n_per = {k: int(len(v)) for k, v in data.items()}
    out: dict = {"H": None, "p": None, "n": int(sum(n_per.values())), "n_per_group": n_per,
                 "n_groups": len(data)}
    if len(data) < 2 or min(n_per.values(), default=0) == 0:
        return {**out, "note": "too few observations"}
    allv = np.concatenate(list(data.values()))
    if np.all(allv == allv[0]):
        return {**out, "H": 0.0, "p": 1.0, "note": "all values identical"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = st.kruskal(*data.values())
    return {**out, "H": _num(r.statistic), "p": _num(r.pvalue)}


def _paired_matrix(groups: Mapping[str, Sequence[float]]) -> tuple[np.ndarray, int]:
    """Stack paired groups into [k, n] keeping blocks (columns) with no NaN in any group."""
    lens = {k: len(v) for k, v in groups.items()}
    if len(set(lens.values())) > 1:
        raise ValueError(f"paired test: groups must have the same length, got {lens}")
    m = np.asarray([np.asarray(v, dtype=float) for v in groups.values()], dtype=float)
    if m.size == 0:
        return m.reshape(len(groups), 0), 0
    keep = np.all(np.isfinite(m), axis=0)
    return m[:, keep], int((~keep).sum())


def friedman(groups: Mapping[str, Sequence[float]]) -> dict:
    """Friedman test on paired groups (same blocks, e.g. frames, in the same order).

    Blocks with a NaN in any group are dropped (``n_dropped``). ``n`` = number of blocks used.
    Blocks with all groups tied carry no information but are kept, as scipy does.
    """
    m, dropped = _paired_matrix(groups)
    k, n = m.shape
    out: dict = {"statistic": None, "p": None, "n": int(n), "n_groups": int(k),
                 "n_dropped": dropped}
    if k < 3 or n < 2:
        return {**out, "note": "too few observations (needs >= 3 groups and >= 2 blocks)"}
    if np.all(m == m[:1, :]):  # every block (column) tied across all groups
        return {**out, "statistic": 0.0, "p": 1.0, "note": "all values identical"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = st.friedmanchisquare(*m)
    stat, p = _num(r.statistic), _num(r.pvalue)
    if stat is None:
        return {**out, "statistic": 0.0, "p": 1.0, "note": "all values identical"}
    return {**out, "statistic": stat, "p": p}


def holm(pvalues: Sequence[float | None]) -> list[float | None]:
    """Holm-Bonferroni step-down adjusted p-values (``None`` entries stay ``None``).

    Sorted ascending, p_(i) -> max_{j<=i} min(1, (m - j + 1) p_(j)), with m the number of
    non-None p-values.
    """
    idx = [i for i, p in enumerate(pvalues) if p is not None]
    m = len(idx)
    order = sorted(idx, key=lambda i: pvalues[i])
    out: list[float | None] = [None] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * float(pvalues[i])))
        out[i] = running
    return out


def wilcoxon_pairs(groups: Mapping[str, Sequence[float]]) -> list[dict]:
    """Pairwise two-sided Wilcoxon signed-rank tests with Holm correction over all pairs.

    Each row: {a, b, statistic, p, p_holm, n, n_nonzero, median_diff (a - b)}. Zero differences
    are dropped (scipy's ``zero_method="wilcox"``); ``n`` = pairs used, ``n_nonzero`` those that
    carry a sign. All differences zero: statistic 0, p = 1.
    """
    m, dropped = _paired_matrix(groups)
    names = list(groups)
    rows = []
    for (i, a), (j, b) in combinations(enumerate(names), 2):
        d = m[i] - m[j]
        nz = int(np.count_nonzero(d))
        row: dict = {"a": a, "b": b, "statistic": None, "p": None, "n": int(d.size),
                     "n_nonzero": nz, "n_dropped": dropped,
                     "median_diff": float(np.median(d)) if d.size else None}
        if d.size == 0:
            row["note"] = "too few observations"
        elif nz == 0:
            row.update(statistic=0.0, p=1.0, note="all differences zero")
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                r = st.wilcoxon(m[i], m[j], zero_method="wilcox", alternative="two-sided")
            row.update(statistic=_num(r.statistic), p=_num(r.pvalue))
            if row["p"] is None:
                row.update(statistic=0.0, p=1.0, note="all differences zero")
        rows.append(row)
    for row, ph in zip(rows, holm([r["p"] for r in rows]), strict=True):
        row["p_holm"] = ph
    return rows


def describe(values: Sequence[float]) -> dict:
    """Median, quartiles, IQR, mean, std, min, max and n of the finite values (None if none)."""
    a = _clean(values)
    if a.size == 0:
        return {"n": 0, "median": None, "q1": None, "q3": None, "iqr": None, "mean": None,
                "std": None, "min": None, "max": None}
    q1, med, q3 = np.percentile(a, [25, 50, 75])
    return {"n": int(a.size), "median": float(med), "q1": float(q1), "q3": float(q3),
            "iqr": float(q3 - q1), "mean": float(a.mean()), "std": float(a.std(ddof=0)),
            "min": float(a.min()), "max": float(a.max())}


def compare(groups: Mapping[str, Sequence[float]]) -> dict:
    """All three tests on one set of paired groups: {kruskal, friedman, wilcoxon}."""
    return {"kruskal": kruskal(groups), "friedman": friedman(groups),
            "wilcoxon": wilcoxon_pairs(groups)}
