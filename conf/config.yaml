# Default study: the thesis' BPE closed loop (N = -5, variable-source op-amp model) from
# section 4.2's initial condition. `system=smd` switches to the SMD study, whose ic and
# sim default to conf/ic/smd.yaml and conf/sim/smd.yaml.
# Every group's options live in conf/<group>/; named studies in
# conf/experiment/ (python -m pipeline +experiment=NAME).
defaults:
  - config_schema
  - system: bpe
  - controller: auto
  - ic: ${system}
  - sim: ${system}
  - store: default
  - recording: default
  - disturbance: none
  - _self_
  # A named study (conf/experiment/NAME.yaml): `experiment=NAME` chooses one. Last, so
  # that its values override everything above, as `+experiment=NAME` did (still taken).
  - experiment: null

hydra:
  run:
    dir: outputs/hydra/runs/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/hydra/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  # No storage option (a credential) in Hydra's .hydra files or console lines
  # (pipeline/cli/secrets.py).
  callbacks:
    redact_secrets:
      _target_: pipeline.cli.secrets.RedactSecrets
