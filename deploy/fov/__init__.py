"""The endoscope's field of view (FOV): the lit disc, octagon or rounded rectangle inside the
black sensor border. The one FOV rule of the project: the detector, ``detector=darkest``, the
importers (``lumenseg.data.case_fov``), evaluation, the collected and rendered labels
(``scope_border``) all take their FOV from this package:

- ``shapes``: given FOVs (circle, octagon, polygon masks), their specs (camera config, manifest,
  case.json) and the synthetic scope border;
- ``detect``: the FOV detected in a frame or a video (``FovRule``, the steps), and ``no_tissue``;
- ``tracker``: the per-video FOV of a stream of frames (``FovTracker``, ``make_fov_tracker``).
"""
