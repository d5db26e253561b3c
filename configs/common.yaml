# Keys shared by every command. Included first in each primary config's defaults list.
name: default          # names the run folder runs/<name>/
runs_dir: runs         # where every output goes (relative to the current directory)
seed: 0
hydra:
  job:
    chdir: false
  run:
    dir: ${runs_dir}/${name}/.hydra/${hydra.job.name}/${now:%Y%m%d-%H%M%S}
  sweep:
    dir: ${runs_dir}/${name}/.hydra/${hydra.job.name}-multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
