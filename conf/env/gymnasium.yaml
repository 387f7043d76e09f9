# Any gymnasium continuous-control env through torchrl's GymEnv (named gymnasium: torchrl
# registers its own "env/gym" node), to check the DDPG stage on problems with known answers:
#   env=gymnasium env.id=Pendulum-v1 model=mlp init=scratch
id: Pendulum-v1
base_env:
  _target_: torchrl.envs.GymEnv
  env_name: ${..id}
transforms:
  float:                            # gymnasium's float64 observations -> float32
    _target_: torchrl.envs.DoubleToFloat
