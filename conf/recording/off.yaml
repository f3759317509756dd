defaults:
  - recording_schema
  - _self_
enabled: false
