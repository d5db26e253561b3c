"""Writers of the source layouts the importers read (``lumenseg-data import ...``), shared by the
importer tests: a video with a folder of masks, a flat folder, a CVC-like folder, a VIA CSV."""

from __future__ import annotations

from pathlib import Path

import cv2


def write_pairs(src: Path, pairs, images: str, labels: str, names) -> Path:
    """``pairs`` [(BGR image, mask)] as ``src/<images>/<name>`` and ``src/<labels>/<name>``."""
    (src / images).mkdir(parents=True, exist_ok=True)
    (src / labels).mkdir(parents=True, exist_ok=True)
    for name, (img, m) in zip(names, pairs, strict=True):
        cv2.imwrite(str(src / images / name), img)
        cv2.imwrite(str(src / labels / name), m)
    return src


def write_flat(src: Path, pairs, base: str = "pat", first: int = 0) -> Path:
    """A flat folder (``image/``, ``label/``, ``<base>_<NNNN>.png`` numbered from ``first``)."""
    return write_pairs(src, pairs, "image", "label",
                       [f"{base}_{first + i:04d}.png" for i in range(len(pairs))])


def write_cvc(src: Path, pairs) -> Path:
    """A CVC-like folder (``bbdd/``, ``gtlumen/``, ``1.bmp``, ``2.bmp``, ...)."""
    return write_pairs(src, pairs, "bbdd", "gtlumen", [f"{i + 1}.bmp" for i in range(len(pairs))])


def write_video(path: Path, images, fps: float = 10) -> Path:
    """``images`` (BGR, all one size) as an MJPG video."""
    h, w = images[0].shape[:2]
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert wr.isOpened()
    for img in images:
        wr.write(img)
    wr.release()
    return path


def write_annotated_video(folder: Path, pairs, mask_name: str, skip: int) -> tuple[Path, Path]:
    """(video, masks folder) for the video importer: ``pairs`` [(BGR image, mask)] as
    ``folder/clip.avi`` and ``folder/m/<mask_name.format(i)>``, frame ``skip`` not annotated (the
    importer then makes two cases of the video)."""
    video = write_video(folder / "clip.avi", [img for img, _ in pairs])
    masks = folder / "m"
    masks.mkdir(parents=True, exist_ok=True)
    for i, (_, m) in enumerate(pairs):
        if i != skip:
            cv2.imwrite(str(masks / mask_name.format(i)), m)
    return video, masks


VIA_HEADER = ("filename,file_size,file_attributes,region_count,region_id,region_shape_attributes,"
              "region_attributes")


def write_via_rects(path: Path, rects) -> Path:
    """A VIA 2 CSV export with one rectangle region per image: ``rects`` [(file, x, y, w, h)]."""
    rows = [VIA_HEADER] + [
        f'{f},1,"{{}}",1,0,"{{""name"":""rect"",""x"":{x},""y"":{y},""width"":{w},'
        f'""height"":{h}}}","{{}}"' for f, x, y, w, h in rects]
    path.write_text("\n".join(rows) + "\n")
    return path
