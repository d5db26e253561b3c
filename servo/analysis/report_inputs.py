"""What ``task=report`` reads, checked before anything is computed or written: the trial
telemetry CSVs, the rig tracker records, and the folder's results.json / config.yaml /
registration.json. A file the report cannot parse is a ValueError (exit 2) naming the file and
its line, column or key, instead of a plot or a table of wrong values (docs/contracts.md,
"Hostile inputs").
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import yaml

#: Telemetry columns holding text (servo.loop.telemetry.COLUMNS; ``flags``: the rig's status);
#: every other column must hold numbers ('' = no value, read as nan).
TEXT_COLUMNS = ("state", "event", "runtime", "flags")
#: Columns every trial telemetry file has (the time base and the loop's state).
REQUIRED_COLUMNS = ("t", "state")


def read_csv_columns(path: Path, required: tuple[str, ...] = REQUIRED_COLUMNS,
                     text: tuple[str, ...] = TEXT_COLUMNS, min_rows: int = 1) -> dict[str, list]:
    """The columns of a telemetry-like CSV as lists: floats ('' -> nan) in numeric columns,
    text columns as servo.loop.telemetry.read_telemetry gives them (a number where one parses).
    ValueError naming the file and line (and column) for: a field over csv's limit, a row with
    fewer or more fields than the header, a non-number in a numeric column, a non-finite ``t``,
    a missing required column, a duplicate column, fewer than ``min_rows`` rows."""
    cols: dict[str, list] = {}
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            try:
                header = next(reader, None)
                if not header:
                    raise ValueError(f"{path}: empty file (a telemetry header expected)")
                dup = sorted({c for c in header if header.count(c) > 1})
                if dup:
                    raise ValueError(f"{path} line 1: duplicate column(s) {dup}")
                missing = [c for c in required if c not in header]
                if missing:
                    raise ValueError(f"{path}: no {', '.join(repr(c) for c in missing)} column "
                                     f"(see docs/contracts.md for the telemetry columns)")
                cols = {c: [] for c in header}
                for row in reader:
                    line = reader.line_num
                    if not row:  # a blank line (csv.DictReader skips them too)
                        continue
                    if len(row) != len(header):
                        raise ValueError(f"{path} line {line}: {len(row)} field(s), the header "
                                         f"has {len(header)}")
                    for c, v in zip(header, row, strict=True):
                        cols[c].append(_value(v, c in text, path, line, c))
            except csv.Error as e:  # e.g. a field over csv's 128 KB limit
                raise ValueError(f"{path} line {reader.line_num}: unreadable CSV ({e})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text ({e})") from None
    if len(cols[header[0]]) < min_rows:
        raise ValueError(f"{path}: no rows")
    if "t" in cols:
        bad = next((i for i, v in enumerate(cols["t"]) if not math.isfinite(v)), None)
        if bad is not None:
            raise ValueError(f"{path} line {bad + 2} column 't': {cols['t'][bad]} (a finite "
                             "time in s expected)")
    return cols


def _value(v: str, is_text: bool, path: Path, line: int, col: str):
    if v == "":
        return float("nan")
    try:
        return float(v)
    except ValueError:
        if is_text:
            return v
        raise ValueError(f"{path} line {line} column {col!r}: {v[:40]!r} is not a number") from None


def read_folder_file(base: Path, name: str) -> dict | None:
    """``base/name`` (a .json or .yaml mapping) or None when absent; ValueError naming the file
    when it does not parse or is not a mapping."""
    f = base / name
    if not f.is_file():
        return None
    try:
        text = f.read_text(encoding="utf-8")
        obj = json.loads(text) if name.endswith(".json") else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as e:
        raise ValueError(f"{f}: cannot parse it ({one_line(e)})") from None
    except RecursionError:
        raise ValueError(f"{f}: cannot parse it (nested too deeply)") from None
    if obj is None and name.endswith(".yaml"):
        return {}
    if not isinstance(obj, dict):
        raise ValueError(f"{f}: expected a mapping (JSON object / YAML mapping), got "
                         f"{type(obj).__name__}")
    return obj


def mapping_key(obj: dict, key: str, where: Path) -> dict:
    """``obj[key]`` when it is a mapping (an absent key or null: {}); ValueError naming it."""
    v = obj.get(key)
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise ValueError(f"{where}: key {key!r} must be a mapping, got {type(v).__name__}")
    return v


def one_line(e: BaseException) -> str:
    return " ".join(str(e).split())
