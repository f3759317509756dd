# Harmonic force(s) amplitude_N cos(2 pi f t), every input in phase: the exact steady-state
# mean power of every primitive at one frequency_Hz or at each of a grid
# (grid.start_Hz, grid.stop_Hz, grid.count, grid.spacing log | linear).
defaults:
  - disturbance_schema
  - _self_
kind: harmonic
inputs: [mass]
amplitude_N: 1.0
frequency_Hz: 0.5
