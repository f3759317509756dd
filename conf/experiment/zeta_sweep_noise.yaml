# @package _global_
# The SMD zeta sweep under a white-noise force on the mass (two-sided spectral density
# S0 = 1e-3 N^2 s/rad over angular frequency, autocorrelation 2 pi S0 delta(tau)): the
# exact stationary mean power into the damper and out of the dlqr force source, zeta from
# 0 to 1.5 in steps of 0.05 (31 runs). Does the controller's source absorb or supply on
# average, and where does that change? (mean_power table; figure zeta_sweep_noise)
#   python -m pipeline -m +experiment=zeta_sweep_noise
defaults:
  - override /system: smd
  - override /controller: dlqr
  - override /ic: smd_fig4_1
  - override /sim: smd
  - override /disturbance: white_noise
  - override /hydra/launcher: joblib
experiment: zeta_sweep_noise
disturbance:
  inputs: [mass]
  s0_N2_s_per_rad: 1.0e-3
hydra:
  launcher:
    n_jobs: -1
  sweeper:
    params:
      system.zeta: 0.00,0.05,0.10,0.15,0.20,0.25,0.30,0.35,0.40,0.45,0.50,0.55,0.60,0.65,0.70,0.75,0.80,0.85,0.90,0.95,1.00,1.05,1.10,1.15,1.20,1.25,1.30,1.35,1.40,1.45,1.50
