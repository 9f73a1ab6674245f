# Planner variant quart-online-5 on the shared backbone (same data, same size, same schedule).
# Data: the clean expert episodes plus DART-style noisy-expert episodes (recovery data,
# python -m tasks.collect --out data/quard_dart --noise 0.8 --seed-base 1000 ...).
# The executed command and the measured velocities are hidden from the planner
# (proprio_command, proprio_velocity: false) so that it cannot copy what it is already
# doing and has to read the image; it still sees roll, pitch, height and foot contacts.
model:
  variant: quart-online-5
  hidden: 256
  layers: 4
  heads: 4
  text_encoder: minilm
  proprio_command: false
  proprio_velocity: false
  film: true  # the instruction conditions the image encoder (FiLM)
train:
  data: data/quard
  extra_data: [data/quard_dart]
  steps: 4000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  experiment: vla_quart-online-5
  export: vla/assets/quart-online-5.pt
