# @package _global_
# Modal initial conditions of the BPE closed loop (N = -5): each of the first three
# modes displaced alone, and the first two together (4 runs). Answers: how the initial
# energy's path through the op-amp source depends on which mode starts it.
#   python -m pipeline -m +experiment=ic_sweep_bpe
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
  - override /hydra/launcher: joblib
experiment: ic_sweep_bpe
ic:
  tip_displacement: null
hydra:
  launcher:
    n_jobs: -1
  sweeper:
    params:
      ic.modal_displacement: "[0.0125],[0.0,0.001],[0.0,0.0,0.0002],[0.0125,0.001]"
