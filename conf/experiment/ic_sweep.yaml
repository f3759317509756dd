# @package _global_
# Initial conditions of the SMD (dlqr, zeta = 0.15): both thesis cases and a grid of
# positions and velocities (8 runs). Answers: when power first flows into or out
# of the source (totals: sign_changes, gross_supplied_J, gross_absorbed_J; ledger: the
# sign of the source power over time). For every initial condition at once, see
# pipeline.allocation.extreme_initial_conditions. The BPE counterpart is
# ic_sweep_bpe.
#   python -m pipeline -m +experiment=ic_sweep
defaults:
  - override /system: smd
  - override /controller: dlqr
  - override /ic: smd_fig4_1
  - override /sim: smd
  - override /hydra/launcher: joblib
experiment: ic_sweep
hydra:
  launcher:
    n_jobs: -1
  sweeper:
    params:
      ic.x0: "[-1.0,-0.5],[0.1,0.0],[1.0,0.0],[0.0,1.0],[-1.0,1.0],[1.0,1.0],[0.5,-0.5],[-0.5,0.5]"
