# Pole placement: s-plane poles mapped by z = exp(s T), as ENERGY1A.M.
defaults:
  - controller_schema
  - _self_
design: place
# null: the system's default poles (-1, -2 for a two-state plant such as the SMD; for larger
# plants each mode keeps its frequency with a damping ratio of at least 0.7).
poles: null
