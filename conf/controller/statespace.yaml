# Any linear controller from its matrices (pipeline/control/designs/statespace.py):
# x_c' = A x_c + B y, u = C x_c + D y on the measured signals y (controller.outputs), sampled
# with a zero-order hold when dt [s] is given (it must be the loop's sample period).
# Give controller.file (.npz or .mat holding A, B, C, D and optionally dt), or the matrices
# here as lists of rows; D alone is a static gain u = D y.
defaults:
  - controller_schema
  - _self_
design: statespace
file: null
a: null
b: null
c: null
d: null
dt: null
outputs: null     # names of states, inputs or ports' <primitive>.effort/.flow; null: the full state
