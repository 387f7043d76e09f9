# The CIL branched network (Codevilla et al. 2018) shrunk for a 2-core CPU, at the env's 64 x 96 crop.
_target_: cirl_trl.models.BranchedActorNet
image_shape: [3, 64, 96]            # C, H, W: the env's image after ToTensorImage and CropResize
conv:                               # [out_channels, kernel, stride], valid padding
  - [16, 5, 3]                      # stride 3 (-> 20 x 31): stride 2 (30 x 46) ~doubles a CPU step
  - [32, 3, 2]
  - [64, 3, 2]
  - [64, 3, 1]                      # -> 64 x 2 x 5
image_fc: [256]
speed_fc: [64, 64]
joint_fc: [256]
branch_fc: [128, 128]               # hidden widths; each branch ends in 3 (steer, throttle, brake)
speed_head_fc: [128]                # hidden widths; the head ends in 1 (speed)
conv_dropout: 0.0                   # as CIL's released code; 0.2 (CIL paper) costs ~40 % more CPU time
fc_dropout: 0.5                     # CIL: 50 % after fully connected hidden layers
batch_norm: true
speed_scale_kmh: 90.0               # [km/h] speed input / this; CIL divides m/s by 25
initial_brake_bias: -3.0            # before the sigmoid: brake 0.05 at the start (EXPERIMENTS E15); 0: PyTorch's init
