# The imitation stage (CIL's training recipe, sized for a CPU).
# Its keys, their defaults and what they allow: ILSchema in cirl_trl/config.py.
defaults:
  - /cirl/il@_here_
