# A series RLC circuit driven by the controller's voltage: 10 ohm, 10 mH, 100 uF
# (omega_0 = 1000 rad/s, zeta = R/2 sqrt(C/L) = 0.5). The source's first node is its +.
defaults:
  - network_schema
  - _self_
elements:
  vs: {kind: voltage, nodes: [p1, ground]}            # input voltage_vs_V
  R: {kind: resistor, nodes: [p1, p2], value: 10.0}   # [ohm]
  L: {kind: inductor, nodes: [p2, p3], value: 0.01}   # [H]; state current_L_A, p2 -> p3
  C: {kind: capacitor, nodes: [p3, ground], value: 1.0e-4}  # [F]; state voltage_C_V
