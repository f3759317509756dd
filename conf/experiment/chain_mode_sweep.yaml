# @package _global_
# The 3-mass chain of chain_modes released in each of its three modes, under the four
# designs (3 x 4 = 12 runs). Answers: how the share of the initial energy taken by the
# sources (against the dampers) depends on the mode that starts the transient and on
# the design (totals: share_total_of_initial per primitive). place uses its default
# poles (each mode damped to 0.7), since a chain has more than the SMD's two.
#   python -m pipeline -m +experiment=chain_mode_sweep
defaults:
  - override /system: chain
  - override /ic: chain_mode
  - override /sim: chain
  - override /hydra/launcher: joblib
experiment: chain_mode_sweep
system:
  masses: [1.0, 1.0, 1.0]
  stiffnesses: [1.0, 1.0, 1.0]
  zeta: 0.05
  dampings: null
  actuators: [1, 3]
controller:
  poles: null
hydra:
  launcher:
    n_jobs: -1
  sweeper:
    params:
      controller: dlqr,place,lqr,energy_lqr
      ic.mode: 1,2,3
