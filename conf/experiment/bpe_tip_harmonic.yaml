# @package _global_
# The thesis' BPE closed loop (N = -5) under a 1 N harmonic force at the beam tip, swept
# over 1 Hz to 2 kHz (600 log-spaced frequencies, one run): the exact steady-state mean
# power into R_f, R_o, the beam damping and out of the op-amp's internal source against
# frequency, the modes marked (mean_power table; figure bpe_tip_harmonic).
#   python -m pipeline +experiment=bpe_tip_harmonic
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
  - override /disturbance: harmonic
experiment: bpe_tip_harmonic
disturbance:
  inputs: [tip]
  amplitude_N: 1.0
  frequency_Hz: null
  grid:
    start_Hz: 1.0
    stop_Hz: 2000.0
    count: 600
    spacing: log
