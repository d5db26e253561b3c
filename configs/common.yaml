# Keys shared by every command. Included first in each primary config's defaults list.
name: default          # names the run folder runs/<name>/
runs_dir: runs         # where every output goes (relative to the current directory)
seed: 0                # random seed of the command (its data, weights or simulation)
hydra:
  job:
    chdir: false             # the command sets job.name to its own name (deploy/plumbing/commands.py)
  help:                      # `<command> --help`: the keys of this command and their defaults
    app_name: ${hydra.job.name}
    header: >-
      ${hydra.help.app_name}: set any key below as key=value (a list: 'key=[a,b]'),
      +key=value adds a key, group=option picks a file of configs/<group>/.
    footer: >-
      Exit codes: 0 done, 1 failed while running, 2 bad input (a key, value or file; nothing
      changed), 3 servo ABORT (docs/contracts.md). --cfg job prints the composed config,
      --hydra-help Hydra's own flags.
    template: |-
      ${hydra.help.header}

      == Config groups (those in this command's defaults apply) ==
      $APP_CONFIG_GROUPS
      == Keys and their defaults ==
      $CONFIG
      ${hydra.help.footer}
  run:
    dir: ${runs_dir}/${name}/.hydra/${hydra.job.name}/${now:%Y%m%d-%H%M%S}
  sweep:
    dir: ${runs_dir}/${name}/.hydra/${hydra.job.name}-multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
