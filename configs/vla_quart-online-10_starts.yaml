# Experiment preset: quart-online-10 trained with a third of every batch drawn from episode
# starts (train.start_share), where the planner has to find the named object in the image
# (BENCHMARKS.md, "Grounding the first turn"). A probe that sees only first frames learns
# the first turn on held-out scenes (scripts/first_frame_probe.py: 0.92); the planners
# trained on uniform samples, where such frames are ~2%, did not. This preset alone did not
# either (0.58 after 3000 steps); the shipped configs/vla_quart-online-10.yaml adds the
# image-summary token and its first-turn pre-training.
# Needs the DART-style episodes too:
#   python -m tasks.collect --out data/quard_dart --tasks all --splits seen --episodes 300 --noise 0.8 --seed-base 1000
model:
  variant: quart-online-10
  hidden: 256
  layers: 4
  heads: 4
  text_encoder: minilm
  proprio_command: false
  film: true
train:
  data: data/quard
  extra_data: [data/quard_dart]
  start_share: 0.3
  start_seconds: 1.0
  steps: 4000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  experiment: vla_quart-online-10_starts
  export: runs/vla_quart-online-10_starts/export.pt
