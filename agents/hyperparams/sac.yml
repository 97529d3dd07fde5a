# SAC hyperparameters for PneumaticTeleop-v0, in rl-zoo3's format (see ppo.yml: the entry `PneumaticTeleop-v0` is
# rl-zoo3's, the section `pneutele` the project's; agents/config.py documents every key).
#   python -m agents.train --algo sac --seed 0            # the residual on the tuned SMC (agents/trained/sac-residual-mixed)
#
# Reasoning for the residual entry (the runs behind it are in docs/learning.md, "SAC and TD3"):
# * The flagship's problem, off-policy: the residual on the tuned SMC (base: tuned-smc), the training mix with the
#   plant randomized per episode (baselines.suite.TRAINING_SPREADS; the SMC keeps the nominal model), trained on
#   the log-compressed reward (reward_log_scale 0.01, as the flagship: the plain reward's rare saturating step
#   transients, -200 to -600 per step, would set the scale of every Q-value), gamma 0.9 as PPO (a 20 ms horizon).
# * zero_init: the actor's mean layer starts at zero (tanh(0) = 0: the tuned SMC bit for bit), its log-std layer
#   at bias -2.3 (std 0.1 before the tanh); the entropy coefficient is learned (target entropy -1, SB3's default
#   -dim(action)) from 0.01 instead of SB3's 1.0, which would first drive the residual towards maximal entropy
#   (per-step rewards are about 0.3 in the log-compressed scale).
# * The first 10k steps (learning_starts) are SB3's uniform random actions (+-1 V of residual): the replay buffer
#   starts with the whole action range around the base controller.
# * Cost on this 2-core CPU sets the rest: one SAC gradient step (two critics, the actor, the entropy coefficient)
#   takes about 8-9 ms on one thread for 64x64 networks and 512-sample batches (17 ms with 128x128 critics, 40 ms
#   with SB3's 256x256), so 16 native copies (the compiled SB3VecEnv), train_freq 1 (one collection step of the 16
#   copies) and gradient_steps 2 (one gradient step per 8 environment steps, 37.5k of them in the 300k budget) fit
#   a run in about 6-8 minutes. The buffer holds the whole run.
# * Observations normalized (VecNormalize; the replay buffer keeps raw observations and SB3 normalizes the
#   samples with the current statistics), rewards not (the off-policy convention of rl-zoo3).
# * learning rate 1e-3 (SB3's SAC default is 3e-4, for budgets of 1M steps and more), tau 0.01.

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
  learning_rate: !!float 1e-3
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 512
  tau: 0.01
  gamma: 0.9
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto_0.01
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU, log_std_init=-2.3)"

# rl-zoo3's entry above is the residual on the paper's SMC with the plain reward (rl-zoo3 has neither a base
# controller nor the reward transform); the project's entries below add them.
pneutele:
  PneumaticTeleop-v0/mixed/residual: &residual
    zero_init: true
    base: tuned-smc
    reward_log_scale: 0.01
    vec_env: native

  # Pure SAC, no SMC underneath: the action is the valve command itself (SB3's default initialization, the
  # paper's gains irrelevant), on the same training mix.
  PneumaticTeleop-v0/mixed/direct:
    <<: *residual
    zero_init: false
    base: paper-smc
    policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.ReLU)"
