# PPO fine-tuning of a behaviour clone (rl-train --algo ppo --demos N --hyperparams this file).
# valveturn_ppo.yml's settings undo the clone within ~20k steps (the critic starts untrained, so the
# first advantages are noise, and std-0.37 exploration is far from the clone's actions). The usual
# remedies, chosen before any fine-tuning result: 10x lower learning rate, clip range 0.05, an early
# stop on the KL to the previous policy, less exploration noise (std 0.14), fewer epochs per rollout,
# and the critic fitted first (`vf_warmup_steps`, a uvms_gym extension: the actor is frozen meanwhile).
uvms_gym/ValveTurn-v1:
  n_timesteps: 100000
  policy: MlpPolicy
  learning_rate: 0.00003
  n_steps: 2048         # per worker
  batch_size: 256
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.05
  target_kl: 0.01
  vf_warmup_steps: 10240  # 5 rollouts of critic-only updates
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -2.0
  bc:
    epochs: 50
    batch_size: 256
    learning_rate: 0.001
