# One rerun recording per run in <store>/recordings/<run_id>.rrd; never opens a viewer
# unless spawn=true.
defaults:
  - recording_schema
  - _self_
enabled: true
spawn: false
