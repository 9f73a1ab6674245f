# Walker (locomotion) training: PPO on 512 batched MuJoCo envs, 2 CPU cores.
env:
  num_envs: 512
  num_threads: 2
  seed: 0
train:
  experiment: walker
  max_iterations: 6000
  max_minutes: 80.0
  save_interval: 50
