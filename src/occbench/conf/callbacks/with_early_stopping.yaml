defaults:
  - default
  - early_stopping
  - _self_
