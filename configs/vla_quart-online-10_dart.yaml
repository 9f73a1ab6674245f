# Experiment preset (not the shipped recipe): quart-online-10 with every remedy tried on
# 2026-12-15 against the planners' weak grounding (BENCHMARKS.md, "Planner experiments"):
# - DART-style recovery data next to the clean episodes (collect it first:
#   python -m tasks.collect --out data/quard_dart --tasks all --splits seen --episodes 300 --noise 0.8 --seed-base 1000),
# - the executed command and the measured velocities hidden from the planner (no copying),
# - the instruction FiLM-conditions the image encoder, max-pooled image tokens.
# 4000 steps took 23.5 min on 2 cores (shared with evaluations); none of it raised closed-loop success or the
# first-turn agreement over the planner shipped then (until the fourth session of 2026-12-15). Any other variant: model.variant=quart ...
model:
  variant: quart-online-10
  hidden: 256
  layers: 4
  heads: 4
  text_encoder: minilm
  proprio_command: false
  proprio_velocity: false
  film: true
  image_pool: max
train:
  data: data/quard
  extra_data: [data/quard_dart]
  steps: 4000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  experiment: vla_quart-online-10_dart
  export: runs/vla_quart-online-10_dart/export.pt
