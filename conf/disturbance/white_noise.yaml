# Stationary Gaussian white-noise force(s): two-sided spectral density S0 over angular
# frequency [N^2 s/rad] (autocorrelation 2 pi S0 delta(tau)); the run adds the exact mean
# power of every primitive (mean_power table). Name the inputs for the system:
# mass (SMD), mass_<i> (chain), tip or point (BPE). Several inputs: s0 applies to each,
# independently, unless density_N2_s_per_rad gives the whole matrix.
defaults:
  - disturbance_schema
  - _self_
kind: white_noise
inputs: [mass]
s0_N2_s_per_rad: 1.0e-3
