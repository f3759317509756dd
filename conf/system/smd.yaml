# Spring-mass-damper of thesis section 3.1 / ENERGY1A.M (m = 1 kg).
defaults:
  - smd_schema
  - _self_
mass: 1.0        # [kg]
stiffness: 1.0   # [N/m]
zeta: 0.15       # damping ratio [-]; set damping (N s/m) and zeta=null to give c instead
damping: null
