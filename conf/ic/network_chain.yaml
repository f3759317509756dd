# The network chain released at rest with mass 1 displaced 0.1 m (as ic=chain_mass): the
# springs' displacements are x_1 - 0 = 0.1 m and x_2 - x_1 = -0.1 m.
defaults:
  - network_ic_schema
  - _self_
name: network_chain
initial: {k1: 0.1, k2: -0.1}   # [m]
