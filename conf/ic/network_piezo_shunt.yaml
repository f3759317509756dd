# The piezo-shunted structure released at rest from 1 mm, the electrodes uncharged.
defaults:
  - network_ic_schema
  - _self_
name: network_piezo_shunt
initial: {k: 0.001}   # [m]; the stack's stiffness moves with it (p_stiffness is dependent)
