"""``lumenseg-synth`` (lumenseg/cli.py): the dataset (lumenseg/data/synth.py) and the README
montage of it (lumenseg/data/synth_montage.py); this module imports both, neither imports it.

    lumenseg-synth out=data/synth cases=12 frames=60 seed=0
    lumenseg-synth montage_only=true                  # only (re)write docs/img/samples.png
"""

from __future__ import annotations

from omegaconf import DictConfig

from lumenseg.data.synth import synthesize
from lumenseg.data.synth_montage import write_montage


def run_synth(cfg: DictConfig) -> None:
    """``lumenseg-synth``: the dataset (and the README montage with montage=true), or only the
    montage (montage_only=true)."""
    if cfg.montage_only:
        print(f"lumenseg-synth: wrote {write_montage(cfg)}")
        return
    s = synthesize(cfg)
    if cfg.montage:
        print(f"lumenseg-synth: wrote {write_montage(cfg)}")
    print(f"lumenseg-synth: {len(s['cases'])} cases, {s['frames']} frames -> {s['out']} "
          f"(test cases {s['test_cases']}, mean lumen area {s['lumen_area_mean']:.3f}, "
          f"{s['seconds']:.1f} s)")


if __name__ == "__main__":  # python -m lumenseg.data.synth_task is lumenseg-synth (lumenseg/cli.py)
    from lumenseg.cli import synth_main

    synth_main()
