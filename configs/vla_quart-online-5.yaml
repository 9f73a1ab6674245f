# Planner variant quart-online-5 on the shared backbone. Since the fifth session of 2026-12-15
# the recipe of configs/vla_quart-online-10.yaml (image-summary token, first-turn
# pre-training, episode-start sampling, DART-style recovery data: collect it first,
#   python -m tasks.collect --out data/quard_dart --tasks all --splits seen --episodes 300 --noise 0.8 --seed-base 1000)
# with labels shifted by its own latency: 2 ACD tokens take 0.125 s under fuyu-8b, about
# 6 control steps (BENCHMARKS.md, "Latency-shifted labels").
model:
  variant: quart-online-5
  hidden: 256
  layers: 4
  heads: 4
  text_encoder: minilm
  proprio_command: false
  film: true
  image_summary: true
train:
  data: data/quard
  extra_data: [data/quard_dart]
  start_share: 0.3
  start_seconds: 1.0
  turn_weight: 1.0
  turn_pretrain_steps: 2500
  target_shift_steps: 6
  steps: 4000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  experiment: vla_quart-online-5
  export: vla/assets/quart-online-5.pt
