# No disturbance: the initial-condition study alone (the default).
defaults:
  - disturbance_schema
  - _self_
kind: none
