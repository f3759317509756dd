# @package _global_
# Energy-aware design of the SMD's dlqr weight R (Q = I, zeta = 0.15, Fig. 4.4's initial
# state): the least external supply energy (gross energy the force source supplies)
# whose exact 1 % energy settling time is at most 3 s; the thesis' R = 1 evaluated beside.
#   python -m pipeline +experiment=design_smd_lqr
defaults:
  - override /system: smd
  - override /controller: dlqr
  - override /ic: smd_fig4_4
  - override /sim: smd
experiment: design_smd_lqr
system:
  zeta: 0.15
recording:
  enabled: false
design:
  objective: external_energy
  parameters:
    - {key: controller.r, lower: 0.01, upper: 100.0, log: true}
  method: bounded
  xatol: 1.0e-4
  constraints:
    settling_time_1pct_s: 3.0
  reference: [1.0]
