# @package _global_
# The worked example of docs "Your own controller": a three-storey shear frame with an
# active mass driver on its top floor (docs/examples/shear_frame/make_model.py writes the model),
# under observer-based control: a sampled Kalman filter on the three floor displacements
# and LQR on its estimate (controller=lqg), released in the frame's first mode.
#   python docs/examples/shear_frame/make_model.py
#   python -m pipeline -cd docs/examples/shear_frame experiment=shear_frame_lqg
defaults:
  - override /system: matrices
  - override /controller: lqg
  - override /ic: matrices
  - override /sim: matrices
experiment: shear_frame_lqg
system:
  file: docs/examples/shear_frame/shear_frame.npz   # from the checkout's root; give another path with system.file=
controller:
  outputs: [position_floor1_m, position_floor2_m, position_floor3_m]
  # Q weights the floors' displacements [1/m^2] and velocities [s^2/m^2], not the AMD's states.
  q: [1.0e8, 1.0e8, 1.0e8, 0.0, 1.0e4, 1.0e4, 1.0e4, 0.0]
  r: 1.0e-2             # [1/N^2]
  process_noise: 1.0e4  # white force noise on the actuator [N^2 s]
  sensor_noise: 1.0e-8  # white noise on each displacement sensor [m^2 s]
  discrete: true        # sampled at the loop's 5 ms (200 Hz), zero-order hold
ic:
  mode: 2               # the frame's first mode (mode 1 is the AMD on its soft bearing, 0.79 Hz)
  amplitude: 0.01       # largest floor displacement [m]
sim:
  horizon: 10.0
  samples: 2001
