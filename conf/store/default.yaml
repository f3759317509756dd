defaults:
  - store_schema
  - _self_
# root: the store folder or URI; default outputs/store (pipeline.io.schema.DEFAULT_STORE_ROOT)
