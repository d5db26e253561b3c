"""``lumenseg-data``: check a dataset, extract frames for labelling (pre-labelled by a model if
asked), or import videos / flat folders / CVC / annotation-tool
exports (VIA, labelme, COCO, CVAT) into the format."""

from __future__ import annotations

import argparse
import sys

from deploy.plumbing.commands import BAD_INPUT, ArgumentParser, argparse_command
from deploy.plumbing.fileio import write_json_atomic
from lumenseg.data.annotation_import import EMPTY_POLICIES, import_annotations
from lumenseg.data.case_fov import parse_fov_option
from lumenseg.data.check import check_dataset, format_report
from lumenseg.data.frames import extract_frames
from lumenseg.data.importers import import_cvc, import_flat, import_video
from lumenseg.data.limits import DEFAULT_MAX_PIXELS, pixel_limit
from lumenseg.data.prelabel import FORMATS as PRELABEL_FORMATS

FOV_HELP = ("field of view, outside which labels are cleared: auto (detected per video, default), "
            "none (labels as drawn), a JSON spec such as '{\"kind\": \"circle\", \"cx\": 320, "
            "\"cy\": 240, \"r\": 230}' (px; kinds circle, octagon, polygon) or a camera config "
            "file (.json/.yaml, the spec or a 'fov' key); recorded in case.json")
MAX_PIXELS_HELP = ("largest image or mask accepted, in pixels (h x w), checked from the file's "
                   f"header before decoding (default {DEFAULT_MAX_PIXELS})")


def _parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog="lumenseg-data", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check", help="validate a dataset and print a summary (never modifies it)")
    c.add_argument("path")
    c.add_argument("--frames", type=int, choices=(1, 3), default=3,
                   help="window length the data is for; 1 makes cases of < 3 frames a warning")
    c.add_argument("--json", dest="json_out", help="also write the report as JSON to this file")
    c.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS, help=MAX_PIXELS_HELP)
    fr = sub.add_parser("frames", help="extract frames of a video or frame folder for labelling, "
                        "optionally pre-labelled by a model (lumenseg/data/frames.py)")
    fr.add_argument("source", help="video file, folder of frames, or a quoted glob")
    fr.add_argument("--out", required=True, help="new folder: images/, frames.json, annotations")
    fr.add_argument("--every", type=int, default=1, help="keep every N-th frame (default 1)")
    fr.add_argument("--prelabel", help="model folder, reference or .onnx whose lumen is written "
                    "as editable polygons")
    fr.add_argument("--format", dest="fmt", choices=PRELABEL_FORMATS,
                    help="annotation tool of the pre-labels (with --prelabel)")
    fr.add_argument("--epsilon", type=float, default=1.0,
                    help="polygon simplification tolerance in px (0: every contour vertex)")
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
    for sp in (v, f, k):
        sp.add_argument("--fov", default="auto", help=FOV_HELP)
        _common_import_options(sp)
    tools = {"via": "VGG Image Annotator 2 export: the CSV or the JSON (polygon/rect/circle/ellipse)",
             "labelme": "a folder of labelme JSON files (and their images)",
             "coco": "a COCO instances JSON (polygons and RLE)",
             "cvat": "a CVAT 'Segmentation mask 1.1' export (zip or unzipped folder)"}
    for tool, helptext in tools.items():
        t = isub.add_parser(tool, help=helptext)
        t.add_argument("--src", required=True, help="the export file or folder")
        t.add_argument("--out", required=True)
        t.add_argument("--images", help="folder of the images (default: beside --src)")
        t.add_argument("--empty", required=True, choices=EMPTY_POLICIES,
                       help="a listed frame without regions: skip it (splits the case there) "
                            "or import it with an empty (all-wall) mask")
        t.add_argument("--label", help="only regions with this label (default: every region)")
        t.add_argument("--case", help="case name prefix (default: the file names' stem)")
        t.add_argument("--fps", type=float)
        t.add_argument("--fov", default="auto", help=FOV_HELP)
        t.add_argument("--no-fov", dest="fov", action="store_const", const="none",
                       help="same as --fov none: keep labels in the black border as drawn")
        _common_import_options(t)
    return ap


def _common_import_options(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--overwrite", action="store_true",
                    help="replace cases of --out that have the name of an imported one (default: "
                         "refuse, nothing written)")
    sp.add_argument("--max-pixels", type=int, default=DEFAULT_MAX_PIXELS, help=MAX_PIXELS_HELP)


def _check(path: str, frames: int, json_out: str | None = None,
           max_pixels: int = DEFAULT_MAX_PIXELS) -> int:
    with pixel_limit(max_pixels):
        rep = check_dataset(path, n_frames=frames)
    print(format_report(rep))
    if json_out:
        write_json_atomic(json_out, {"ok": rep.ok, "summary": rep.summary,
                                     "problems": [p.__dict__ for p in rep.problems]})
    return 0 if rep.ok else BAD_INPUT


def _run(args: argparse.Namespace) -> int:
    if args.cmd == "check":
        return _check(args.path, args.frames, args.json_out, args.max_pixels)
    if args.cmd == "frames":
        doc = extract_frames(args.source, args.out, args.every, args.prelabel, args.fmt,
                             args.epsilon)
        found = sum(r.get("prelabel", {}).get("found", False) for r in doc["frames"])
        print(f"wrote {doc['n_frames']} frames to {args.out}/images"
              + (f"; pre-labels ({args.fmt}) on {found} of them; after correcting: "
                 f"{doc['prelabel']['import']}" if doc["prelabel"] else ""))
        return 0
    fov = parse_fov_option(args.fov)
    ow = args.overwrite
    with pixel_limit(args.max_pixels):
        if args.kind == "video":
            cases = import_video(args.video, args.masks, args.out, args.case, args.fps, fov=fov,
                                 overwrite=ow)
        elif args.kind == "flat":
            cases = import_flat(args.src, args.out, fps=args.fps, fov=fov, overwrite=ow)
        elif args.kind == "cvc":
            cases = import_cvc(args.src, args.out, args.case, fov=fov, overwrite=ow)
        else:
            cases = import_annotations(args.kind, args.src, args.out, args.empty, args.images,
                                       args.case, args.label, args.fps, fov, overwrite=ow)
    print(f"imported {len(cases)} case(s) into {args.out}: {', '.join(cases)}")
    return _check(args.out, 1 if args.kind == "cvc" else 3, max_pixels=args.max_pixels)


def main(argv: list[str] | None = None) -> int:
    return argparse_command(_parser(), _run, argv)


if __name__ == "__main__":
    sys.exit(main())
