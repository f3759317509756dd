# The RLC circuit's capacitor charged to 1 V, no current.
defaults:
  - network_ic_schema
  - _self_
name: network_rlc
initial: {C: 1.0}   # [V]
