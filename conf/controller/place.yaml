# Pole placement: s-plane poles mapped by z = exp(s T), as ENERGY1A.M.
defaults:
  - controller_schema
  - _self_
design: place
poles: [-1.0, -2.0]
