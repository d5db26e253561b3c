"""Extracting an export's zip (CVAT) without a zip bomb or a path out of the folder.

Every entry is checked before anything is extracted: its name stays inside the destination
(no absolute path, no ``..``), its declared size is at most ``ENTRY_MAX_BYTES``, an entry above
``RATIO_FROM_BYTES`` expands at most ``MAX_RATIO`` times its compressed size, the declared total
is at most ``TOTAL_MAX_BYTES`` and fits the free space of the destination's disk, and there are
at most ``MAX_ENTRIES``. Extraction then streams each entry and stops at its declared size
(a lying header cannot write more). Symbolic-link entries are refused.
"""

from __future__ import annotations

import shutil
import stat
import zipfile
from pathlib import Path, PurePosixPath

from lumenseg.data.format import DatasetError

ENTRY_MAX_BYTES = 512 << 20   # one entry, declared uncompressed size (bytes)
TOTAL_MAX_BYTES = 8 << 30     # all entries together (bytes)
MAX_RATIO = 100               # uncompressed / compressed, for entries above RATIO_FROM_BYTES
RATIO_FROM_BYTES = 1 << 20
MAX_ENTRIES = 200_000
_CHUNK = 1 << 20


def check_zip(z: zipfile.ZipFile, src: Path, free_bytes: int | None = None) -> int:
    """Refuse a zip whose entries break the limits above (DatasetError naming ``src`` and the
    entry); the declared total size in bytes otherwise."""
    infos = z.infolist()
    if len(infos) > MAX_ENTRIES:
        raise DatasetError(f"{src}: {len(infos)} entries, more than the {MAX_ENTRIES} an export "
                           "may have")
    total = 0
    for zi in infos:
        where = f"{src} entry {zi.filename!r}"
        name = PurePosixPath(zi.filename.replace("\\", "/"))
        if name.is_absolute() or ".." in name.parts or (name.parts and ":" in name.parts[0]):
            raise DatasetError(f"{where}: path leaves the archive's folder (absolute or '..')")
        if stat.S_ISLNK(zi.external_attr >> 16):
            raise DatasetError(f"{where}: symbolic link entries are refused")
        if zi.file_size > ENTRY_MAX_BYTES:
            raise DatasetError(f"{where}: declares {zi.file_size >> 20} MB uncompressed, more than "
                               f"the {ENTRY_MAX_BYTES >> 20} MB an entry may have")
        if zi.file_size > RATIO_FROM_BYTES and zi.file_size > MAX_RATIO * max(zi.compress_size, 1):
            raise DatasetError(f"{where}: expands {zi.file_size / max(zi.compress_size, 1):.0f}x "
                               f"({zi.compress_size} -> {zi.file_size} bytes), more than the "
                               f"{MAX_RATIO}x allowed (a zip bomb?)")
        total += zi.file_size
    if total > TOTAL_MAX_BYTES:
        raise DatasetError(f"{src}: entries total {total >> 20} MB uncompressed, more than the "
                           f"{TOTAL_MAX_BYTES >> 20} MB allowed")
    if free_bytes is not None and total > free_bytes:
        raise DatasetError(f"{src}: entries total {total >> 20} MB uncompressed, the disk has "
                           f"{free_bytes >> 20} MB free")
    return total


def extract_zip(src: Path, dest: Path) -> Path:
    """Check (``check_zip``) then extract ``src`` into the existing folder ``dest``."""
    try:
        with zipfile.ZipFile(src) as z:
            check_zip(z, src, shutil.disk_usage(dest).free)
            for zi in z.infolist():
                target = dest / zi.filename.replace("\\", "/")
                if zi.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                left = zi.file_size
                with z.open(zi) as fin, open(target, "wb") as fout:
                    while left > 0:
                        block = fin.read(min(_CHUNK, left))
                        if not block:
                            break
                        fout.write(block)
                        left -= len(block)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError,
            RuntimeError) as e:  # RuntimeError: an encrypted entry
        raise DatasetError(f"{src}: not a readable zip ({e})") from None
    return dest
