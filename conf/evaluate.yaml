# Primary config of `python -m pipeline evaluate`: simulate one gain set.
defaults:
  - config
  - _self_

hydra:
  run:
    dir: outputs/evaluate/${controller.name}_${now:%Y%m%d-%H%M%S}
