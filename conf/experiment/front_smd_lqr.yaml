# @package _global_
# Trade-off front of the SMD's dlqr family (Q = I, R from 0.01 to 100, zeta = 0.15, Fig.
# 4.4's initial state): exact 1 % energy settling time against the external supply
# energy, without and with a buffer (supply: unbounded, 81 % round trip); the thesis'
# R = 1 placed on it. 10 s horizon at the thesis' 8 ms period, so slow designs settle.
#   python -m pipeline +experiment=front_smd_lqr
defaults:
  - override /system: smd
  - override /controller: dlqr
  - override /ic: smd_fig4_4
  - override /sim: smd
experiment: front_smd_lqr
system:
  zeta: 0.15
sim:
  horizon: 10.0
  samples: 1251
recording:
  enabled: false
supply:
  enabled: true
  efficiency: 0.81
design:
  objective: settling_time
  second_objective: external_energy
  parameters:
    - {key: controller.r, lower: 0.01, upper: 100.0, log: true}
  grid_points: 41
  reference: [1.0]
