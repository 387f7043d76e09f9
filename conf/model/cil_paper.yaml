# The exact CIL branched network (Codevilla et al. 2018) at its 88 x 200 input: CIRL's actor.
_target_: cirl_trl.models.BranchedActorNet
image_shape: [3, 88, 200]           # C, H, W
conv:                               # [out_channels, kernel, stride], valid padding
  - [32, 5, 2]
  - [32, 3, 1]
  - [64, 3, 2]
  - [64, 3, 1]
  - [128, 3, 2]
  - [128, 3, 1]
  - [256, 3, 1]
  - [256, 3, 1]
image_fc: [512, 512]
speed_fc: [128, 128]
joint_fc: [512]
branch_fc: [256, 256]               # hidden widths; each branch ends in 3 (steer, throttle, brake)
speed_head_fc: [256, 256]           # hidden widths; the head ends in 1 (speed)
conv_dropout: 0.2                   # CIL: 20 % after conv layers
fc_dropout: 0.5                     # CIL: 50 % after fully connected hidden layers
batch_norm: true
speed_scale_kmh: 90.0               # [km/h] speed input / this; CIL divides m/s by 25
initial_brake_bias: -3.0            # before the sigmoid: brake 0.05 at the start (EXPERIMENTS E15); 0: PyTorch's init
