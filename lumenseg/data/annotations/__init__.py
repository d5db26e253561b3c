"""Readers of annotation-tool exports, one module per tool: ``via`` (CSV or JSON), ``labelme``,
``coco``, ``cvat`` (segmentation masks); ``frame``: the annotated frame, its vertex checks and the
rasteriser. lumenseg.data.annotation_import turns their frames into dataset cases.

Every importer reads the tool's export into frames ``(file name, regions)``, rasterises polygons
with OpenCV (``cv2.fillPoly``, sub-pixel vertices), merges all regions of a frame into one lumen
mask (union), orders frames by the number at the end of the file name, groups them by the name
before that number (one group = one video) and splits each group into runs of consecutive frames,
one case per run (``<case>_part<k>``), exactly as the video importer does.

A frame the tool lists but without any region is handled by ``empty``: ``"skip"`` leaves it out
(which splits the run there), ``"empty"`` imports it with an all-wall mask. Labels outside the field
of view (the black border of real endoscopes, ``deploy.fov``) are set to wall unless ``fov=False``.
``case.json`` records the tool, the annotation file, and per frame the source file and its number
of regions.

Hostile exports (docs/contracts.md, "Hostile inputs"): every vertex must be a finite number (else
an error naming the file and region); a region is cut at the image border by the rasteriser, with
a warning when any vertex lies outside the image, and refused when a vertex lies more than one
image size outside it (no drawing tool puts one there). Sizes are checked against the pixel
limit before anything is decoded (``lumenseg.data.limits``).
"""
