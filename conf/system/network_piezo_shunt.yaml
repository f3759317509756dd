# A one-DOF structure (10 kg on 3e6 N/m, zeta 0.5 %) with a piezo stack (blocked
# capacitance 2 uF, coupling 0.632 N/V, short-circuit stiffness 1e6 N/m; generalised
# coupling k^2 = Theta^2 / (Cp K) = 0.05) shunted by a resistor and an inductor in series,
# tuned as Hagood and von Flotow (1991): L = 1 / (omega_oc^2 Cp) = 1.19 H at the
# open-circuit frequency 648 rad/s, R = 240 ohm. A force on the mass is the controller's.
defaults:
  - network_schema
  - _self_
elements:
  m: {kind: mass, nodes: [a], value: 10.0}              # [kg]
  k: {kind: spring, nodes: [a, ground], value: 3.0e6}   # [N/m]
  c: {kind: damper, nodes: [a, ground], value: 63.0}    # [N s/m]
  p: {kind: piezo, electrical: [e1, ground], mechanical: [a, ground], value: 0.632, capacitance: 2.0e-6,
      stiffness: 1.0e6}                                 # Theta [N/V], Cp [F], k_sc [N/m]
  L: {kind: inductor, nodes: [e1, e2], value: 1.19}     # shunt [H]
  R: {kind: resistor, nodes: [e2, ground], value: 240.0}  # shunt [ohm]
  f: {kind: force, nodes: [a, ground]}                  # [N]
