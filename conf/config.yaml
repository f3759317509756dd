# Default study. Every group's options live in conf/<group>/; named studies in
# conf/experiment/ (python -m pipeline +experiment=NAME).
defaults:
  - config_schema
  - system: smd
  - controller: dlqr
  - ic: smd_fig4_1
  - sim: smd
  - store: default
  - recording: default
  - _self_

hydra:
  run:
    dir: outputs/hydra/runs/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/hydra/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
