# The network system's default initial condition (conf/system/network.yaml, the SMD):
# the spring displaced 0.1 m, the mass at rest, as smd_fig4_1. `initial` names storages
# (velocity of a mass m/s, displacement of a spring m, voltage of a capacitor V, current
# of an inductor A; the others start at 0); or ic.initial=null ic.x0=[...], the state.
defaults:
  - network_ic_schema
  - _self_
name: network
initial: {k: 0.1}   # [m]
x0: null
