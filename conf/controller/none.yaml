# Open loop: no control force.
defaults:
  - controller_schema
  - _self_
design: none
