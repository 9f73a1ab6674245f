# Smoke-test preset: a few PPO iterations on a handful of envs (seconds).
env:
  num_envs: 16
  num_threads: 1
  seed: 0
train:
  experiment: walker_quick
  max_iterations: 3
  num_steps_per_env: 8
  save_interval: 2
  actor_hidden_dims: [32, 32]
  critic_hidden_dims: [32, 32]
