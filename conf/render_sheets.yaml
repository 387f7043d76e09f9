# python recipes/render_sheets.py: the PNG sheets under docs/ (every weather, every town).
# Its keys, their defaults and what they allow: RenderSheetsSchema in cirl_trl/config.py.
defaults:
  - /cirl/render_sheets@_here_
  - override hydra/help: cirl
  - _self_

weather_view:            # where the sheets' cameras stand (a town's settings; towns.png: in each town)
  town: town1
  task: navigation_dynamic
  pose_index: 2
  terminate_on_collision: false

hydra:
  run:
    dir: runs/render_sheets/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
