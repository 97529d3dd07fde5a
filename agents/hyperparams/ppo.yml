# PPO hyperparameters for PneumaticTeleop-v0, in rl-zoo3's layout (agents/config.py documents every key).
# Key: PneumaticTeleop-v0/<scenario>/<action_mode>. The shipped residual policy is the first entry, trained with
#   python -m agents.train --algo ppo --scenario mixed --seed 0
#
# Reasoning for the residual entry:
# * zero_init + log_std_init -2.3 (std 0.1, i.e. 0.1 V of exploration with residual_scale 0.2): training starts
#   at the SMC closed loop and explores gently; a unit std would add a 1 V random command every 2 ms, far more
#   chattering than SMC's own, and the first updates would only learn to undo it.
# * gamma 0.98 (a 0.1 s horizon): tracking error and command changes respond within tens of milliseconds
#   (the SMC surface has delta = 60 rad/s), so long horizons only add variance.
# * 8 sub-environments of 10 s episodes (5000 steps): the mixed preset draws a new operator, spring and human
#   force per episode, and 8 parallel draws keep each rollout from covering a single scenario.
# * VecNormalize on observations and rewards: the observation is already scaled to order one, but S and the
#   error rate span decades between free space and contact.

PneumaticTeleop-v0/mixed/residual: &residual
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_envs: 8
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  zero_init: true
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -2.3, ortho_init: true}

# The same scenario-specific entries, for studies on one preset (soft/stiff spring, human force).
PneumaticTeleop-v0/soft-spring/residual: *residual
PneumaticTeleop-v0/stiff-spring/residual: *residual
PneumaticTeleop-v0/human-force/residual: *residual

# Pure PPO, no SMC underneath (baselines/): the action is the valve command itself, so exploration must be
# wider (std 0.37, about 1.8 V) and the policy starts from the default initialization (a neutral valve).
PneumaticTeleop-v0/mixed/direct:
  <<: *residual
  zero_init: false
  policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -1.0, ortho_init: true}
