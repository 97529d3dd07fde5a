name: sac-residual-mixed-seed0
algo: sac
key: PneumaticTeleop-v0/mixed/residual
seed: 0
n_timesteps: 300000
env_kwargs:
  plant_randomization: &id001
    mass: 0.1
    lugre: 0.15
    viscous: 0.15
    discharge: 0.1
    valve_gain: 0.1
    valve_tau: 0.15
    dead_volume: 0.1
    supply_pressure: 0.05
    temperature: 0.03
  scenario: mixed
  action_mode: residual
  gains:
    delta: 103.50267216030109
    K_rb: 271.5878672961135
    a: 2.6477541820495696
    phi: 0.0
hyperparams:
  n_timesteps: 300000.0
  policy: MlpPolicy
  n_envs: 16
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0
  zero_init: true
  base: tuned-smc
  reward_log_scale: 0.01
  env_kwargs:
    plant_randomization: *id001
  learning_rate: 0.001
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 512
  tau: 0.01
  gamma: 0.9
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto_0.01
  policy_kwargs:
    net_arch:
    - 64
    - 64
    activation_fn: relu
    log_std_init: -2.3
command: python -m agents.train --algo sac --base tuned-smc --seed 0 1 2 --log-folder
  runs/offpolicy --no-progress-bar --eval-freq 25000 --eval-episodes 8 --eval-seconds
  5 --save-freq 100000
resume_count: 0
resumed_from: []
git_commit: 4416fc813e97490e01ccba6e59366b7317371f1d
versions:
  python: 3.11.7
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  gymnasium: 1.4.0
  numpy: 2.4.6
policy_files:
  format: pneutele-policy-1
  weights: policy.pt
  normalization: normalization.json
  observation_dim: 15
  action_low:
  - -1.0
  action_high:
  - 1.0
