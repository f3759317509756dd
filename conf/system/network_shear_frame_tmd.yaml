# A two-storey shear frame with a tuned mass damper on the top floor: floors of 1000 kg,
# storey stiffnesses 1e6 N/m and dampings 2000 N s/m (first mode 3.11 Hz), a 70 kg TMD
# (5 % of the first mode's modal mass) tuned by Den Hartog's rules (frequency ratio
# 1/(1 + mu), damping ratio sqrt(3 mu / (8 (1 + mu)^3)) = 0.128), and an actuator force
# on the top floor as the controller's input.
defaults:
  - network_schema
  - _self_
elements:
  m1: {kind: mass, nodes: [floor1], value: 1000.0}            # [kg]
  k1: {kind: spring, nodes: [floor1, ground], value: 1.0e6}   # storey 1 [N/m]
  c1: {kind: damper, nodes: [floor1, ground], value: 2000.0}  # [N s/m]
  m2: {kind: mass, nodes: [floor2], value: 1000.0}
  k2: {kind: spring, nodes: [floor2, floor1], value: 1.0e6}   # storey 2: drift x_2 - x_1
  c2: {kind: damper, nodes: [floor2, floor1], value: 2000.0}
  md: {kind: mass, nodes: [tmd], value: 70.0}                 # the TMD
  kd: {kind: spring, nodes: [tmd, floor2], value: 24200.0}    # tuned to 18.6 rad/s
  cd: {kind: damper, nodes: [tmd, floor2], value: 333.0}
  u: {kind: force, nodes: [floor2, ground]}                   # actuator on the top floor [N]
