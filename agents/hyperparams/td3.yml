# TD3 hyperparameters for PneumaticTeleop-v0, in rl-zoo3's format (see ppo.yml: the entry `PneumaticTeleop-v0` is
# rl-zoo3's, the section `pneutele` the project's; agents/config.py documents every key).
#   python -m agents.train --algo td3 --seed 0            # the residual on the tuned SMC (agents/trained/td3-residual-mixed)
#
# The residual entry is SAC's (sac.yml gives the reasoning: the flagship's problem, the tuned SMC base, the
# randomized plant, the log-compressed reward, gamma 0.9, 16 native copies, one gradient step per 8 environment
# steps, 300k steps) with TD3's own parts:
# * zero_init zeroes the actor's last linear layer (before its tanh) and copies it to the target actor: training
#   starts at the tuned SMC bit for bit.
# * Exploration is Gaussian action noise of std 0.1 (0.1 V of residual with residual_scale 0.2); the target
#   policy smoothing noise (0.2, clipped at 0.5) and the actor update every second critic step (policy_delay 2)
#   are SB3's and rl-zoo3's defaults.
# * learning rate 1e-3 (rl-zoo3's TD3 default), tau 0.01.
# * A TD3 gradient step costs about half of SAC's (one actor update per two critic updates, no entropy term).

PneumaticTeleop-v0:
  n_timesteps: !!float 3e5
  policy: MlpPolicy
  n_envs: 16
  normalize: {norm_obs: true, norm_reward: false, clip_obs: 10.0}
  callback: agents.callbacks.ZeroInitCallback
  env_kwargs:
    scenario: mixed
    action_mode: residual
    plant_randomization: {mass: 0.1, lugre: 0.15, viscous: 0.15, discharge: 0.1, valve_gain: 0.1, valve_tau: 0.15,
                          dead_volume: 0.1, supply_pressure: 0.05, temperature: 0.03}
  noise_type: normal
  noise_std: 0.1
  learning_rate: !!float 1e-3
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 512
  tau: 0.01
  gamma: 0.9
  train_freq: 1
  gradient_steps: 2
  policy_delay: 2
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU)"

# rl-zoo3's entry above is the residual on the paper's SMC with the plain reward (rl-zoo3 has neither a base
# controller nor the reward transform); the project's entries below add them.
pneutele:
  PneumaticTeleop-v0/mixed/residual: &residual
    zero_init: true
    base: tuned-smc
    reward_log_scale: 0.01
    vec_env: native

  # Pure TD3, no SMC underneath: the action is the valve command itself, with wider exploration noise (1 V).
  PneumaticTeleop-v0/mixed/direct:
    <<: *residual
    zero_init: false
    base: paper-smc
    noise_std: 0.2
