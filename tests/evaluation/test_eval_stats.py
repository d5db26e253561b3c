"""The statistics against hand-checkable cases."""

import math

import numpy as np
import pytest
from scipy import stats as st

from lumenseg.evaluation import stats


def test_kruskal_identical_groups_p_one():
    g = [0.8, 0.9, 0.7, 0.85]
    r = stats.kruskal({"sf": g, "mf": list(g), "ens": list(g)})
    assert r["p"] == pytest.approx(1.0)
    assert r["H"] == pytest.approx(0.0)
    assert r["n"] == 12 and r["n_per_group"] == {"sf": 4, "mf": 4, "ens": 4}


def test_kruskal_all_constant_defined():
    r = stats.kruskal({"a": [1.0, 1.0], "b": [1.0, 1.0]})
    assert (r["H"], r["p"], r["note"]) == (0.0, 1.0, "all values identical")


def test_kruskal_shifted_groups_small_p():
    rng = np.random.default_rng(0)
    a = rng.normal(0, 0.1, 30)
    r = stats.kruskal({"a": a, "b": a + 1.0, "c": a + 2.0})
    assert r["p"] < 1e-6


def test_kruskal_hand_computed():
    # ranks: a = 1,2,3 ; b = 4,5,6 -> H = 12/(6*7) * (6^2/3 + 15^2/3) - 3*7 = 27/7
    r = stats.kruskal({"a": [1, 2, 3], "b": [4, 5, 6]})
    assert r["H"] == pytest.approx(27 / 7)
    assert r["p"] == pytest.approx(st.chi2.sf(27 / 7, 1))


def test_kruskal_empty_group():
    r = stats.kruskal({"a": [1, 2], "b": []})
    assert r["p"] is None and r["note"] == "too few observations"


def test_friedman_identical_and_shifted():
    g = [0.1, 0.5, 0.3, 0.9]
    r = stats.friedman({"a": g, "b": g, "c": g})
    assert (r["statistic"], r["p"], r["n"]) == (0.0, 1.0, 4)
    # each block ranks a < b < c: chi2 = 12/(n k (k+1)) * sum R^2 - 3 n (k+1) with R = n, 2n, 3n
    n = 6
    base = np.arange(n, dtype=float)
    r = stats.friedman({"a": base, "b": base + 10, "c": base + 20})
    expected = 12 / (n * 3 * 4) * (n**2 + (2 * n) ** 2 + (3 * n) ** 2) - 3 * n * 4
    assert r["statistic"] == pytest.approx(expected)
    assert r["p"] == pytest.approx(math.exp(-expected / 2))  # chi2 with 2 dof


def test_friedman_drops_nan_blocks_and_too_few():
    r = stats.friedman({"a": [1, np.nan, 3], "b": [2, 2, 4], "c": [3, 1, 5]})
    assert r["n"] == 2 and r["n_dropped"] == 1
    r = stats.friedman({"a": [1], "b": [2], "c": [3]})
    assert r["p"] is None
    with pytest.raises(ValueError, match="same length"):
        stats.friedman({"a": [1, 2], "b": [1], "c": [1, 2]})


def test_holm_known_example():
    # textbook example: p = 0.01, 0.04, 0.03, 0.005 -> sorted 0.005*4, 0.01*3, 0.03*2, 0.04*1
    adj = stats.holm([0.01, 0.04, 0.03, 0.005])
    assert adj == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert stats.holm([0.5, None, 0.9]) == [pytest.approx(1.0), None, pytest.approx(1.0)]


def test_wilcoxon_pairs():
    x = np.linspace(0, 1, 12)
    c = x + 0.5 + 0.01 * np.arange(12)  # distinct differences: scipy's exact test, no tie resampling
    rows = stats.wilcoxon_pairs({"a": x, "b": x, "c": c})
    by = {(r["a"], r["b"]): r for r in rows}
    assert by[("a", "b")]["p"] == 1.0 and by[("a", "b")]["note"] == "all differences zero"
    assert by[("a", "c")]["p"] == pytest.approx(st.wilcoxon(x, c).pvalue)
    assert by[("a", "c")]["p"] < 0.01 and by[("a", "c")]["n_nonzero"] == 12
    ps = [r["p"] for r in rows]
    assert [r["p_holm"] for r in rows] == pytest.approx(stats.holm(ps))
    assert all(r["p_holm"] >= r["p"] for r in rows)


def test_describe():
    d = stats.describe([1, 2, 3, 4, np.nan])
    assert d["n"] == 4 and d["median"] == 2.5 and d["iqr"] == pytest.approx(1.5)
    assert stats.describe([])["median"] is None


def test_friedman_constant_but_different_groups():
    # each group constant, but a < b < c in every block: maximal Friedman statistic, not "identical"
    n = 5
    r = stats.friedman({"a": [0.0] * n, "b": [0.5] * n, "c": [1.0] * n})
    assert r["statistic"] == pytest.approx(2.0 * n) and r.get("note") is None
    assert r["p"] == pytest.approx(math.exp(-n))
