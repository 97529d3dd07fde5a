# PPO hyperparameters for PneumaticTeleop-v0, in rl-zoo3's format (agents/config.py documents every key).
#
# * The entry `PneumaticTeleop-v0` is rl-zoo3's: its keys only (the algorithm's arguments, n_timesteps, policy,
#   n_envs, normalize, env_kwargs, policy_kwargs as its "dict(...)" string, lin_<x> schedules, callback), so that
#     python -m rl_zoo3.train --algo ppo --env PneumaticTeleop-v0 --gym-packages pneutele_gym \
#         --conf-file agents/hyperparams/ppo.yml
#   (from the repository root) trains the mixed/residual configuration on SB3's DummyVecEnv, zero-initialized by
#   the callback agents.callbacks.ZeroInitCallback.
# * The section `pneutele` holds the project's own keys, one entry per configuration
#   `PneumaticTeleop-v0/<scenario>/<action_mode>`, each on top of the rl-zoo3 entry (mappings merge key by key):
#     python -m agents.train --algo ppo --scenario mixed --seed 0
#   rl-zoo3 ignores this section; agents.train reads policy_kwargs' string without evaluating it.
#
# The shipped policies under agents/trained/ were trained with an earlier version of this entry (8 DummyVecEnv
# copies, 512-step rollouts, 10 epochs of 256-sample minibatches, no plant randomization, the old human force
# law): their config.yml records the settings each one was trained with.
#
# Reasoning for the residual entry (the pilot runs behind the PPO choices, 300k steps each, scored on validation
# episodes of the mixed preset, are listed in docs/learning.md):
# * zero_init + log_std_init -1.2 (std 0.3, i.e. 0.3 V of exploration with residual_scale 0.2): training starts
#   at the SMC closed loop. Exploration is cheap in chattering cost (the reward's du term grows by ~0.004 per
#   step at this std, against SMC's own ~0.15) but costs tracking; std 0.1 and 0.5 scored worse in the pilots.
# * gamma 0.9, gae_lambda 0.8 (a 20 ms horizon): tracking error and command changes respond within tens of
#   milliseconds (the SMC surface has delta = 60 rad/s); gamma 0.95-0.98 and 0.6-0.8 scored worse in the pilots.
# * 256 copies of the native vector env (vec_env: native, the default), 64-step rollouts (16384 samples), 5 epochs
#   of 4096-sample minibatches: the configuration scripts/bench_training.py measures (tens of thousands of steps
#   per second on this 2-core machine, docs/learning.md), so 10M steps fit in minutes. The mixed preset draws a
#   new operator, spring and human force per episode, and 256 parallel draws keep each rollout from covering a few
#   scenarios only.
# * The plant is randomized per episode (baselines.suite.TRAINING_SPREADS; the controller keeps the nominal
#   model), as the tuned baselines are: the benchmark's mismatch-* scenarios lie outside these spreads.
# * learning rate 1e-3 falling linearly to 0; VecNormalize on observations and rewards: the observation is
#   already scaled to order one, but S and the error rate span decades between free space and contact.
# * residual_scale stays at the environment's 0.2 (1 V of authority): 0.5 scored worse in the pilots.
# * base: paper-smc (the residual adds to the paper's SMC); --base tuned-smc or bl-smc for the tuned ones.
# * 1e7 steps: about 5 minutes on this 2-core machine (32-38k steps/s measured, docs/learning.md).

PneumaticTeleop-v0:
  n_timesteps: !!float 1e7
  policy: MlpPolicy
  n_envs: 256
  normalize: {norm_obs: true, norm_reward: true, clip_obs: 10.0}
  env_kwargs:
    scenario: mixed
    action_mode: residual
    plant_randomization: {mass: 0.1, lugre: 0.15, viscous: 0.15, discharge: 0.1, valve_gain: 0.1, valve_tau: 0.15,
                          dead_volume: 0.1, supply_pressure: 0.05, temperature: 0.03}
  callback: agents.callbacks.ZeroInitCallback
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
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.2, ortho_init=True)"

pneutele:
  PneumaticTeleop-v0/mixed/residual: &residual
    zero_init: true
    base: paper-smc
    vec_env: native

  # The same settings for studies on one preset (soft/stiff spring, human force).
  PneumaticTeleop-v0/soft-spring/residual: *residual
  PneumaticTeleop-v0/stiff-spring/residual: *residual
  PneumaticTeleop-v0/human-force/residual: *residual

  # Pure PPO, no SMC underneath (baselines/): the action is the valve command itself, so the policy starts from
  # SB3's default initialization (a near-neutral valve) with wider exploration (std 0.37, about 1.8 V).
  PneumaticTeleop-v0/mixed/direct:
    zero_init: false
    vec_env: native
    policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-1.0, ortho_init=True)"
