# @package _global_
# Pole placement against LQR and the energy-weighted LQR on the SMD, over damping ratios
# and both thesis initial conditions (5 x 4 x 2 = 40 runs). Answers: how each design
# splits the initial energy between damper and source, and its peak force and peak
# source power (runs table: peak_input, totals: peak_power_W).
#   python -m pipeline -m +experiment=place_vs_lqr
defaults:
  - override /system: smd
  - override /ic: smd_fig4_1
  - override /sim: smd
  - override /hydra/launcher: joblib
experiment: place_vs_lqr
hydra:
  launcher:
    n_jobs: -1
  sweeper:
    params:
      controller: dlqr,place,lqr,energy_lqr
      system.zeta: 0.0,0.15,0.5,0.7,1.0
      ic: smd_fig4_1,smd_fig4_4
