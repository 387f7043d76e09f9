# torchrl's MLFlowLogger; tracking_uri null: an MLflow file store in the run's mlruns/.
# A server: logger.tracking_uri=http://host:5000
_target_: torchrl.record.loggers.MLFlowLogger
exp_name: ???                 # set by the recipe (imitation, ddpg)
tracking_uri: null
video_fps: 10
