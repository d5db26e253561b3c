"""benchmarks/loop_rate.py: gathers the metrics of runs at several loop rates; bad input exit 2."""

import json

from benchmarks.loop_rate import main


def _results(folder, rts):
    folder.mkdir(parents=True)
    trials = [{"trial": f"t{i}", "seed": i, "outcome": "DONE", "rt": rt, "st": 2 * rt,
               "sse": 0.1, "os_x": 1.0, "os_y": float("nan")} for i, rt in enumerate(rts)]
    (folder / "results.json").write_text(json.dumps({"trials": trials, "frame_wh": [160, 120]}))
    return folder


def test_gathers_each_rate_and_refuses_bad_pairs(tmp_path, capsys):
    a, b = _results(tmp_path / "a", [8.0, 10.0]), _results(tmp_path / "b", [6.0, 7.0, 8.0])
    out = tmp_path / "o.json"
    assert main(["--centering", f"10={a}", f"30={b}", "--out", str(out)]) == 0
    d = json.loads(out.read_text())["tasks"]["centering"]
    assert d["10"]["rt"]["mean"] == 9.0 and d["30"]["rt"]["n"] == 3
    assert d["30"]["st"]["mean"] == 14.0 and d["10"]["os_y"]["n"] == 0   # nan is not averaged
    assert "| rt | 9 ± 1.4 (n=2) | 7 ± 1 (n=3) |" in capsys.readouterr().out
    out.unlink()
    for bad in ([f"x={a}"], [f"10={tmp_path / 'none'}"], [str(a)]):
        assert main(["--centering", *bad, "--out", str(out)]) == 2
        assert "loop_rate: --centering" in capsys.readouterr().err and not out.exists()
    assert main(["--out", str(out)]) == 2
