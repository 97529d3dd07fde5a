name: ppo-residual-mixed-seed1
algo: ppo
key: PneumaticTeleop-v0/mixed/residual
seed: 1
n_timesteps: 2000000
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
hyperparams:
  n_timesteps: 2e6
  policy: MlpPolicy
  n_envs: 256
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
  zero_init: true
  base: paper-smc
  env_kwargs:
    plant_randomization: *id001
  n_steps: 64
  batch_size: 4096
  n_epochs: 5
  gamma: 0.9
  gae_lambda: 0.8
  learning_rate: lin_1e-3
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
    - 64
    - 64
    activation_fn: tanh
    log_std_init: -1.2
    ortho_init: true
command: python -m agents.train --seed 0 1 2 --log-folder runs/retrain --no-progress-bar
  --eval-freq 1000000 --eval-episodes 8 --eval-seconds 5 --save-freq 5000000 --hyperparams
  n_timesteps=2e6
resume_count: 0
resumed_from: []
git_commit: 3fb44622cf6ccb5041ce5afbed2231188f37dffd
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
