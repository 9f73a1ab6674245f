# Planner variant quart-online-5 (the shipped chunk-5 ACD tokenizer's 2 tokens per chunk of 5
# commands) on the shared backbone:  python -m vla.train --config configs/vla_quart-online-5.yaml
# Since the thirty-ninth session (2026-12-20) configs/vla_quart-online-10.yaml's recipe as it is (read its
# header for what each part is for), on the same data (data/quard, data/quard_dart), so that the variants
# differ in their action vocabulary alone, but for code_smoothing (quart-online-10's since the fiftieth
# session, for its three-token chunks; not tried here) and the labels' shift: 2 ACD tokens take
# 0.05 + 2 x 0.0375 = 0.125 s under fuyu-8b, which the closed loop tells the planner as 7 control steps
# (the first step at or after the answer's arrival, `Planner.expect_latency`), so target_shift_steps 7.
# Its steps too, 18000, since the forty-fifth session (2026-12-22; 13000 before, as quart-online-10's until
# the fortieth): on an fp32 CPU the 45-min budget stops the run before its cosine schedule ends. The shipped
# vla/assets/quart-online-5.pt is this file as it is, on an AMD EPYC (fp32), stopped by the budget at step
# 15145, the best validation step 15000 exported (BENCHMARKS.md, "The shorter chunks on 18000 steps").
model:
  variant: quart-online-5
  hidden: 256
  layers: 4
  heads: 4
  text_encoder: minilm+colour
  text_dim: 388
  proprio_command: false
  proprio_velocity: false
  film: true
  image_summary: true
  backbone_grid: false
  latency_input_steps: 20
  stop_head: true
  colour_match: true
train:
  data: data/quard
  extra_data: [data/quard_dart]
  start_share: 0.3
  start_seconds: 1.0
  turn_weight: 1.0
  turn_pretrain_steps: 2500
  instruction_swap: 0.3
  instruction_swap_tasks: [crawl, go_avoid]
  target_shift_steps: 7
  random_shift_share: 0.5
  ema_decay: 0.999
  colour_synonyms: 0.5
  hue_share: 0.5
  hue_tasks: [crawl]
  precision: auto  # bf16 where the CPU / GPU has fast bf16, else fp32
  steps: 18000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  compile: true  # since the fifty-first session; the shipped file trained eagerly (BENCHMARKS.md, "A compiled step")
  experiment: vla_quart-online-5
  export: vla/assets/quart-online-5.pt
