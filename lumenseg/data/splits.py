"""Case-grouped splits: a held-out test set, k folds over the rest, and the final 70/30 split.

``splits.json`` (written once per run name, read by every later stage)::

    {"dataset": ROOT, "seed": 0, "test": [case, ...],
     "folds": [{"train": [case, ...], "val": [case, ...]}, ...],
     "final": {"train": [[case, frame], ...], "val": [[case, frame], ...], "grouped": false}}
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from deploy.plumbing.config import check_keys, plain_config
from deploy.plumbing.fileio import write_json_atomic
from lumenseg.data.format import DatasetError, DatasetInfo, load_dataset, read_json

SPLIT_DEFAULTS: dict = {
    "test_cases": None,
    "test_fraction": 0.2,
    "n_folds": 3,
    "val_fraction": 0.3,
    "grouped_final": False,
    "seed": 0,
}


def check_split_options(split: Mapping | None) -> dict:
    """``data.split`` with its defaults filled in, after checking each value (ValueError naming
    ``data.split.<key>``, the value and what is expected): before any splits file is written."""
    opts = {**SPLIT_DEFAULTS, **check_keys(split, SPLIT_DEFAULTS, "data.split")}
    n = opts["n_folds"]
    if isinstance(n, bool) or not isinstance(n, int | float) or not float(n).is_integer() or n < 2:
        raise ValueError(f"data.split.n_folds={n!r}: expected an integer >= 2 (the number of "
                         "case-grouped cross-validation folds)")
    for key, lo_open in (("test_fraction", False), ("val_fraction", True)):
        v = opts[key]
        ok = isinstance(v, int | float) and not isinstance(v, bool) and (
            0 < v < 1 if lo_open else 0 <= v < 1)
        if not ok:
            raise ValueError(f"data.split.{key}={v!r}: expected a fraction in "
                             f"{'(0' if lo_open else '[0'}, 1)")
    tc = opts["test_cases"]
    if tc is not None and (isinstance(tc, str) or not isinstance(tc, list | tuple)):
        raise ValueError(f"data.split.test_cases={tc!r}: expected null or a list of case names")
    return opts


def check_data_split(cfg: Mapping) -> None:
    """The splits check of a command's whole config (train, cv, evaluate, ablate; their
    pre-Hydra check, deploy.plumbing.preflight): ``data.split`` when the config has one."""
    data = cfg.get("data") if hasattr(cfg, "get") else None
    if data is not None and data.get("split") is not None:
        check_split_options(plain_config(data["split"]))


def _choose_test(ds: DatasetInfo, test_cases, test_fraction: float, rng) -> list[str]:
    ids = [c.case_id for c in ds.cases]
    if test_cases is None:
        test_cases = ds.meta.get("test_cases")
    if test_cases is not None:
        test = [str(c) for c in test_cases]
        unknown = sorted(set(test) - set(ids))
        if unknown:
            raise DatasetError(f"data.split.test_cases: {unknown} are not cases of {ds.root}")
        return test
    n = int(round(test_fraction * len(ids)))
    n = min(max(n, 1 if test_fraction > 0 else 0), len(ids) - 1)
    return sorted(rng.permutation(ids)[:n].tolist())


def make_splits(
    ds: DatasetInfo,
    test_cases: list[str] | None = None,
    test_fraction: float = 0.2,
    n_folds: int = 3,
    seed: int = 0,
    val_fraction: float = 0.3,
    grouped_final: bool = False,
) -> dict:
    """Build the splits of ``ds`` (see the module docstring); deterministic for a seed."""
    from sklearn.model_selection import GroupKFold  # lazy: a 1-5 s import; checks need none of it

    rng = np.random.default_rng(seed)
    test = _choose_test(ds, test_cases, test_fraction, rng)
    rest = [c for c in ds.cases if c.case_id not in set(test)]
    if len(rest) < n_folds:
        raise DatasetError(
            f"{ds.root}: {len(rest)} non-test cases, but {n_folds} case-grouped folds need at "
            f"least {n_folds}"
        )
    order = rng.permutation(len(rest))
    rest = [rest[i] for i in order]
    groups = [c.case_id for c in rest for _ in c.frames]
    dummy = np.zeros(len(groups))
    folds = []
    for tr, va in GroupKFold(n_splits=n_folds).split(dummy, groups=groups):
        folds.append({"train": sorted({groups[i] for i in tr}), "val": sorted({groups[i] for i in va})})
    items = [[c.case_id, f] for c in rest for f in c.frames]
    if grouped_final:
        ids = [c.case_id for c in rest]
        n_val = max(1, int(round(val_fraction * len(ids))))
        val_ids = set(rng.permutation(ids)[:n_val].tolist())
        final = {"train": [i for i in items if i[0] not in val_ids],
                 "val": [i for i in items if i[0] in val_ids], "grouped": True}
    else:
        perm = rng.permutation(len(items))
        n_val = max(1, int(round(val_fraction * len(items))))
        val_idx = set(perm[:n_val].tolist())
        final = {"train": [it for k, it in enumerate(items) if k not in val_idx],
                 "val": [it for k, it in enumerate(items) if k in val_idx], "grouped": False}
    splits = {"dataset": str(ds.root), "seed": seed, "test": sorted(test), "folds": folds,
              "final": final}
    validate_splits(splits, ds)
    return splits


def validate_splits(splits: Mapping, ds: DatasetInfo | None = None, where: str = "splits") -> None:
    """Raise DatasetError if a case is in two folds' val sets, or test leaks into train/val."""
    test = set(splits["test"])
    seen: set[str] = set()
    for k, fold in enumerate(splits["folds"]):
        tr, va = set(fold["train"]), set(fold["val"])
        for name, part in (("train", tr), ("val", va)):
            leak = part & test
            if leak:
                raise DatasetError(f"{where}: fold {k} {name} contains test cases {sorted(leak)}")
        if tr & va:
            raise DatasetError(f"{where}: fold {k} has cases in both train and val: {sorted(tr & va)}")
        if va & seen:
            raise DatasetError(f"{where}: cases {sorted(va & seen)} are in the val set of two folds")
        seen |= va
    for name in ("train", "val"):
        leak = {c for c, _ in splits["final"][name]} & test
        if leak:
            raise DatasetError(f"{where}: final {name} contains test cases {sorted(leak)}")
    if ds is not None:
        ids = {c.case_id for c in ds.cases}
        used = test | seen | {c for c, _ in splits["final"]["train"]}
        missing = sorted(used - ids)
        if missing:
            raise DatasetError(f"{where}: cases {missing} are not in the dataset {ds.root}")


def save_splits(path: str | Path, splits: Mapping) -> Path:
    path = Path(path)
    write_json_atomic(path, dict(splits))
    return path


def load_splits(path: str | Path) -> dict:
    splits = read_json(Path(path), "splits.json")
    for key in ("test", "folds", "final"):
        if key not in splits:
            raise DatasetError(f"{path}: splits.json lacks key {key!r}")
    validate_splits(splits, where=str(path))
    return splits


def split_names(splits: Mapping) -> list[str]:
    return [f"fold_{k}" for k in range(len(splits["folds"]))] + ["final", "test"]


def split_items(
    splits: Mapping, ds: DatasetInfo, split: str
) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """(train, val) lists of (case, frame) for ``split`` in fold_<k> | final | test.

    For ``test`` the first list is empty and the second holds every test frame.
    """
    names = split_names(splits)
    if split not in names:
        raise ValueError(f"split {split!r} does not exist; expected one of {names}")

    def frames_of(case_ids) -> list[tuple[str, int]]:
        return [(c, f) for c in sorted(case_ids) for f in ds.case(c).frames]

    if split == "test":
        return [], frames_of(splits["test"])
    if split == "final":
        fin = splits["final"]
        return [(c, int(f)) for c, f in fin["train"]], [(c, int(f)) for c, f in fin["val"]]
    fold = splits["folds"][int(split.split("_")[1])]
    return frames_of(fold["train"]), frames_of(fold["val"])


def _same_dataset(made_from: Path, ds: DatasetInfo) -> bool:
    """True unless ``made_from`` is another existing dataset than ``ds`` (a copy of the same
    dataset, same name and cases, counts as the same; a moved one that no longer exists too)."""
    if made_from.resolve() == Path(ds.root).resolve():
        return True
    try:
        other = read_json(made_from / "dataset.json", "dataset.json")
    except DatasetError:
        return True   # moved or deleted: the case check (validate_splits) still applies
    return (other.get("name"), other.get("cases")) == (ds.meta.get("name"), ds.meta.get("cases"))


def ensure_splits(cfg_data: Mapping, runs_dir: str | Path, name: str) -> Path:
    """Return ``runs_dir/name/splits.json``, creating it from ``cfg_data`` if it is missing.

    An existing file is validated against the dataset at ``cfg_data.root`` (missing cases or
    a test case in training are errors, before any work starts).
    """
    ds = load_dataset(cfg_data["root"])
    path = Path(runs_dir) / name / "splits.json"
    if path.exists():
        splits = load_splits(path)
        made_from = splits.get("dataset")
        if made_from and not _same_dataset(Path(made_from), ds):
            raise DatasetError(
                f"{path} was made from the dataset {made_from}, but data.root is "
                f"{cfg_data['root']}: use the same data.root, or another name= for another "
                "dataset (the splits, runs and evaluation of a name belong to one dataset)")
        validate_splits(splits, ds, where=str(path))
        return path
    opts = check_split_options(cfg_data.get("split"))
    tc = opts["test_cases"]
    splits = make_splits(ds, test_cases=list(tc) if tc is not None else None,
                         test_fraction=float(opts["test_fraction"]), n_folds=int(opts["n_folds"]),
                         seed=int(opts["seed"]), val_fraction=float(opts["val_fraction"]),
                         grouped_final=bool(opts["grouped_final"]))
    return save_splits(path, splits)
