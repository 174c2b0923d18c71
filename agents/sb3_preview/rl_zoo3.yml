# rl_zoo3 hyperparameters of agents/sb3_preview (written by python -m benchmarks.train.sb3.zoo --update-reference from the preset; do not edit by hand).
#   python -m rl_zoo3.train --algo ppo --env MRQuarterCar-v0 --gym-packages mr_suspension_env \
#       --conf-file agents/sb3_preview/rl_zoo3.yml --seed 0 --eval-freq -1 -f runs/zoo
#   python -m benchmarks.train.sb3.zoo --import-run runs/zoo/ppo/MRQuarterCar-v0_1 --preset sb3_preview
# The training roads are drawn per episode (TrainingRoads) where the preset spreads them over its cars; --eval-freq -1: rl_zoo3 2.9's eval env does not get this file's env_kwargs (the import's held-out table is the evaluation).
MRQuarterCar-v0:
  n_envs: 64
  n_timesteps: 12800000.0
  policy: MlpPolicy
  normalize: true
  learning_rate: 0.001
  batch_size: 2000
  n_steps: 2000
  n_epochs: 5
  gamma: 0.998
  gae_lambda: 1.0
  clip_range: 0.2
  ent_coef: 0.0
  use_sde: true
  sde_sample_freq: -1
  policy_kwargs: 'dict(net_arch={''pi'': [], ''vf'': [64, 64]}, log_std_init=-3.0)'
  env_kwargs:
    preview_time: 0.5
    preview_points: 10
    observation:
    - deflection
    - deflection_rate
    - body_vel
    - body_acc
    - wheel_vel
    - current
    - wk_state
    - road_preview
    - road_velocity_preview
    action: force
    duration: 10.0
  env_wrapper:
  - mr_suspension_env.wrappers.CommonRoadTwin:
      current: 0.0
  - mr_suspension_env.wrappers.TrainingRoads
  - gymnasium.wrappers.RescaleAction:
      min_action: -1.0
      max_action: 1.0
  callback: benchmarks.train.sb3.callbacks.FreezeLogStd
