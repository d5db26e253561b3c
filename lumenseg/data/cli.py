"""``lumenseg-data``: check a dataset, or import videos / flat folders / CVC into the format."""

from __future__ import annotations

import argparse
import sys

from lumenseg.data.check import check_dataset, format_report
from lumenseg.data.format import DatasetError
from lumenseg.data.importers import import_cvc, import_flat, import_video

EXIT_INVALID = 2


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lumenseg-data", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check", help="validate a dataset and print a summary (never modifies it)")
    c.add_argument("path")
    c.add_argument("--frames", type=int, choices=(1, 3), default=3,
                   help="window length the data is for; 1 makes cases of < 3 frames a warning")
    c.add_argument("--json", dest="json_out", help="also write the report as JSON to this file")
    imp = sub.add_parser("import", help="import data into the standard format, then check it")
    isub = imp.add_subparsers(dest="kind", required=True)
    v = isub.add_parser("video", help="a video file (mp4/avi) + a folder of per-frame masks")
    v.add_argument("--video", required=True)
    v.add_argument("--masks", required=True, help="mask images named by 0-based frame number")
    v.add_argument("--out", required=True)
    v.add_argument("--case", help="case name (default: the video's file name)")
    v.add_argument("--fps", type=float)
    f = isub.add_parser("flat", help="flat image/ + label/ folders, names <base><4-digit index>")
    f.add_argument("--src", required=True)
    f.add_argument("--out", required=True)
    f.add_argument("--fps", type=float)
    k = isub.add_parser("cvc", help="CVC-EndoSceneStill (bbdd/ + gtlumen/)")
    k.add_argument("--src", required=True)
    k.add_argument("--out", required=True)
    k.add_argument("--case", default="cvc")
    return ap


def _check(path: str, frames: int, json_out: str | None = None) -> int:
    rep = check_dataset(path, n_frames=frames)
    print(format_report(rep))
    if json_out:
        from lumenseg.data.format import write_json_atomic

        write_json_atomic(json_out, {"ok": rep.ok, "summary": rep.summary,
                                     "problems": [p.__dict__ for p in rep.problems]})
    return 0 if rep.ok else EXIT_INVALID


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.cmd == "check":
            return _check(args.path, args.frames, args.json_out)
        if args.kind == "video":
            cases = import_video(args.video, args.masks, args.out, args.case, args.fps)
        elif args.kind == "flat":
            cases = import_flat(args.src, args.out, fps=args.fps)
        else:
            cases = import_cvc(args.src, args.out, args.case)
        print(f"imported {len(cases)} case(s) into {args.out}: {', '.join(cases)}")
        return _check(args.out, 3 if args.kind != "cvc" else 1)
    except (DatasetError, OSError) as e:
        print(f"lumenseg-data: error: {e}", file=sys.stderr)
        return EXIT_INVALID


if __name__ == "__main__":
    sys.exit(main())
