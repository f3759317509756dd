# LQR on a Kalman filter's estimate (pipeline/control/designs/lqg.py): the filter reads the
# measured signals controller.outputs (null: the full state) with white noise of intensity
# sensor_noise [signal units^2 s], and takes white force noise of intensity process_noise
# [input units^2 s] on each input; Q = diag(q) (identity when null), R = r I.
# discrete: true samples the loop (ZOH; dlqr and the one-step predictor), false is continuous.
defaults:
  - controller_schema
  - _self_
design: lqg
q: null
r: 1.0
discrete: true
outputs: null
process_noise: 1.0
sensor_noise: 1.0e-4
