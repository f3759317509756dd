# @package _global_
# A 3-mass chain (1 kg, 1 N/m, element damping ratio 0.05) under dlqr (Q = I, R = 1)
# with forces at the first and the last mass, released at rest in its first mode (0.1 m
# at the free end). Shows how the energy of one mode leaves through the dampers and the
# two sources, and which source absorbs more.
#   python -m pipeline +experiment=chain_modes
defaults:
  - override /system: chain
  - override /controller: dlqr
  - override /ic: chain_mode
  - override /sim: chain
experiment: chain_modes
system:
  masses: [1.0, 1.0, 1.0]
  stiffnesses: [1.0, 1.0, 1.0]
  zeta: 0.05
  dampings: null
  actuators: [1, 3]
ic:
  mode: 1
  amplitude: 0.1
