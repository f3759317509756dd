# @package _global_
# The BPE transformer ratio N across its stable range (14 runs; the stability limits are near
# +25 and -249): settling time, damping and op-amp energy, op-amp peak power against its
# rating, actuator voltage against the piezo limit (runs: settling_time_5pct_s,
# opamp_peak_power_W, actuator_peak_voltage_V, rating_exceeded; totals per primitive).
#   python -m pipeline -m +experiment=n_sweep
defaults:
  - override /system: bpe
  - override /controller: none
  - override /ic: bpe_section4_2
  - override /sim: bpe
  - override /hydra/launcher: joblib
experiment: n_sweep
hydra:
  launcher:
    n_jobs: -1
  sweeper:
    params:
      system.circuit.n_ratio: -240.0,-200.0,-150.0,-100.0,-60.0,-30.0,-15.0,-5.0,-2.0,2.0,5.0,10.0,20.0,24.0
system:
  stages:
    root_locus: true  # the figure checks its stability limits against the stored locus
