# A lumped network from its netlist (pipeline/systems/network.py; docs/own-structure.md,
# "From a netlist"): elements keyed by name, joined at named nodes; `ground` is the
# inertial frame and the electrical ground. This one is the SMD of system=smd (1 kg,
# 1 N/m, c = 0.3 N s/m: zeta 0.15) driven by the controller's force. Kinds and the unit
# of each `value`: mass kg, inerter kg, spring N/m, damper N s/m, capacitor F, inductor H,
# resistor ohm, transformer ratio (primary/secondary), gyrator ohm (primary/secondary),
# voice_coil Bl N/A and piezo Theta N/V with capacitance F and optional stiffness N/m
# (electrical/mechanical); sources force, velocity, current, voltage take no value.
defaults:
  - network_schema
  - _self_
elements:
  m: {kind: mass, nodes: [a], value: 1.0}            # [kg]; a mass' other terminal is the inertial frame
  k: {kind: spring, nodes: [a, ground], value: 1.0}  # [N/m]; state displacement_k_m = x_a - x_ground
  c: {kind: damper, nodes: [a, ground], value: 0.3}  # [N s/m]
  f: {kind: force, nodes: [a, ground]}               # input force_f_N, pushing node a
