# Smoke-test preset: a tiny planner, a few steps, the dependency-free text encoder.
model:
  variant: quart
  hidden: 32
  layers: 1
  heads: 2
  mlp: 64
  text_encoder: hashing
train:
  steps: 6
  batch_size: 8
  eval_every: 3
  warmup_steps: 2
  experiment: vla_quick
