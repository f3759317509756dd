# @package _global_
# Trade-off front of the BPE's turns ratio N (negative branch, -40 to -1, section 4.2's
# initial state): exact 1 % energy settling time against the external energy of the
# op-amp's source, with the supply analysis (unbounded buffer, 81 % round trip) of every
# candidate; the thesis' N = -5 placed on it. 2001 samples: the ledger is exact at any
# sample count, and the front's 15 runs take a minute.
#   python -m pipeline +experiment=front_bpe
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
experiment: front_bpe
sim:
  samples: 2001
recording:
  enabled: false
supply:
  enabled: true
  efficiency: 0.81
design:
  objective: settling_time
  second_objective: external_energy
  parameters:
    - {key: system.circuit.n_ratio, lower: -40.0, upper: -1.0}
  grid_points: 14
  reference: [-5.0]
