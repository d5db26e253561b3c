"""benchmarks/reference_acceptance.py judges issue 12's criteria from the runs' own JSON."""

import importlib.util
from pathlib import Path

spec = importlib.util.spec_from_file_location(
    "reference_acceptance", Path(__file__).resolve().parents[1] / "benchmarks" /
    "reference_acceptance.py")
acc = importlib.util.module_from_spec(spec)
spec.loader.exec_module(acc)


def _nav(det, path, success=True, ct=0.0, mae=0.5):
    return {"detector": det, "path": path, "success": success, "contact_time_s": ct, "mae": mae}


def _results(item):
    return {it["criterion"]: it["result"] for it in item}


def test_navigation_against_the_oracle_of_the_same_run():
    res = {"trials": [_nav("oracle", "B", ct=1.0, mae=0.8), _nav("oracle", "B", ct=1.0, mae=0.8),
                      _nav("reference", "B", ct=1.1, mae=1.0), _nav("reference", "B", ct=1.3,
                                                                    mae=1.2)]}
    r = _results(acc.check_navigation(res, "reference", None))
    assert r["navigation B: all reach the goal"] == "pass"
    assert r["navigation B: contact time <= oracle + 20 %"] == "pass"   # 1.2 <= 1.2
    assert r["navigation B: MAE <= oracle + 0.3 mm"] == "pass"          # 1.1 <= 1.1
    res["trials"][3].update(success=False, contact_time_s=2.0)
    r = _results(acc.check_navigation(res, "reference", None))
    assert r["navigation B: all reach the goal"] == "fail"
    assert r["navigation B: contact time <= oracle + 20 %"] == "fail"
    # no oracle trials for the path: the comparison is missing, not passed
    r = _results(acc.check_navigation({"trials": [_nav("reference", "A")]}, "reference", None))
    assert r["navigation A: contact time <= oracle + 20 %"] == "missing"


def test_centring_heldout_and_no_lumen_rules():
    cen = {"trials": [{"detector": "reference", "st": 9.0, "sse": 1.0},
                      {"detector": "reference", "st": float("nan"), "sse": 0.5}]}
    assert acc.check_centering(cen, "reference")[0]["result"] == "fail"  # one never settled
    cen["trials"][1]["st"] = 12.0
    assert acc.check_centering(cen, "reference")[0]["result"] == "pass"
    rounds = {"rounds": [{"round": 0, "heldout_median_dsc": {"ensemble": 0.96, "sf": 0.97,
                                                             "mf": 0.95}}]}
    r = _results(acc.check_heldout(rounds, None))
    assert r["held-out hue: ensemble median DSC >= 0.95"] == "pass"
    assert r["held-out hue: joint ensemble >= both members"] == "fail"
    nl = {"found_fraction": 0.005, "frames": 200, "uniform_found_bgr": [[0, 0, 0]],
          "uniform_frames": 27}
    r = _results(acc.check_no_lumen(nl))
    assert r["no lumen: found=False on >= 99 % of no-lumen frames"] == "pass"
    assert r["no lumen: never on a uniform frame"] == "fail"
