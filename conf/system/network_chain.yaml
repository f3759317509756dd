# The chain of conf/system/chain.yaml as a netlist: three 1 kg masses, 1 N/m springs
# and 0.1 N s/m dampers (zeta 0.05), mass 1 next to the ground, a free end and the
# control force on mass 1. Spring k2 joins n2 to n1, so its displacement is x_2 - x_1.
defaults:
  - network_schema
  - _self_
elements:
  m1: {kind: mass, nodes: [n1], value: 1.0}
  k1: {kind: spring, nodes: [n1, ground], value: 1.0}
  c1: {kind: damper, nodes: [n1, ground], value: 0.1}
  m2: {kind: mass, nodes: [n2], value: 1.0}
  k2: {kind: spring, nodes: [n2, n1], value: 1.0}
  c2: {kind: damper, nodes: [n2, n1], value: 0.1}
  m3: {kind: mass, nodes: [n3], value: 1.0}
  k3: {kind: spring, nodes: [n3, n2], value: 1.0}
  c3: {kind: damper, nodes: [n3, n2], value: 0.1}
  f1: {kind: force, nodes: [n1, ground]}
