# @package _global_
# Energy-aware design of the BPE's turns ratio N (negative branch): the least external
# energy of the op-amp's source whose 741 stays within its power rating and whose 1 %
# energy settling time is at most 3 s; the thesis' N = -5 evaluated beside.
#   python -m pipeline +experiment=design_bpe
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: design_bpe
sim:
  samples: 2001
recording:
  enabled: false
design:
  objective: external_energy
  parameters:
    - {key: system.circuit.n_ratio, lower: -40.0, upper: -0.5}
  method: bounded
  xatol: 0.01
  rating: true
  constraints:
    settling_time_1pct_s: 3.0
  reference: [-5.0]
