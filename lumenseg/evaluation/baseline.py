"""Classical baselines scored beside the networks (``evaluate.baselines``, default ``[darkest]``).

``darkest`` is ``deploy.darkest`` (dark-region detector with the field-of-view mask), run on the
camera-size test frames in video order with one detector per case, exactly as on the rig. Its
rows go to ``summary.json["baselines"]`` and a section of report.md; they are kept out of the
statistical tests, which compare the networks (the paper's question).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from deploy.darkest import DarkestRegionDetector
from deploy.plumbing.fileio import write_text_atomic
from deploy.sources import read_image
from lumenseg.evaluation import scoring

BASELINES = ("darkest",)


def check_baselines(names: Iterable[str]) -> list[str]:
    names = list(names or [])
    bad = [n for n in names if n not in BASELINES]
    if bad:
        raise ValueError(f"evaluate.baselines: unknown {bad}; expected some of {list(BASELINES)}")
    return names


def baseline_rows(name: str, ds, items: Sequence[tuple[str, int]], gt_of) -> list[dict]:
    """Per-frame score rows of baseline ``name`` on ``items`` ((case, frame) pairs)."""
    rows, det, last = [], None, None
    for c, f in sorted(items):
        if c != last:
            det, last = DarkestRegionDetector(), c
        d = det.update(read_image(ds.case(c).image_path(f)))
        rows.append({"case": c, "frame": f, **scoring.frame_scores(d.mask, gt_of(c, f)),
                     "found": bool(d.found)})
    return rows


def _num(v, fmt: str) -> str:
    return "n/a" if v is None else format(float(v), fmt)


def baseline_section(baselines: Mapping[str, Mapping], networks: Mapping[str, Mapping]) -> str:
    """A markdown section: median DSC and centre error of each baseline beside each network."""
    lines = ["", "## Classical baseline (not a network)", "",
             "The dark-region detector (`detector=darkest`, deploy/darkest.py: blurred intensity, "
             "field-of-view mask, darkest connected region, moments) on the same test frames.", "",
             "| Detector | median DSC | median centre error (px) | frames without a centre |",
             "|---|---|---|---|"]
    for name, m in {**networks, **{f"{k} (baseline)": v for k, v in baselines.items()}}.items():
        ce = m["center_error_px"]
        lines.append(f"| {name} | {_num(m['dsc'].get('median'), '.3f')} | "
                     f"{_num(ce.get('median'), '.1f')} | {ce.get('n_missing', 0)} |")
    return "\n".join(lines) + "\n"


def append_section(report_path: Path, text: str) -> None:
    write_text_atomic(report_path, Path(report_path).read_text() + text)
