# Planner variant quart (the QUART baseline) on the shared backbone. Since 2026-12-15 (fourth session)
# trained to ground the instruction (BENCHMARKS.md, "Grounding the first turn"): the
# image-summary token with its auxiliary turn head, 2500 steps of first-turn pre-training
# of the image path, a third of every batch from episode starts, and the DART-style
# recovery data next to the clean episodes (collect it first:
#   python -m tasks.collect --out data/quard_dart --tasks all --splits seen --episodes 300 --noise 0.8 --seed-base 1000).
# Since the fifth session (2026-12-15) its labels are latency-shifted like quart-online-10's,
# by its own latency: under fuyu-8b a 12-token answer takes 0.5 s = 25 control steps, so the
# frame at step s is labelled with the expert's command at s + 25 (BENCHMARKS.md,
# "Latency-shifted labels"). The baseline is trained for the latency it runs under, as
# quart-online-10 is for its own; the comparison is then of the action vocabularies alone.
# Since the sixth session (2026-12-15), as quart-online-10: the measured base velocity and yaw
# rate hidden (proprio_velocity: false) and 8000 steps (BENCHMARKS.md, "Hiding the measured velocity").
# Since the seventh session (2026-12-15): 15% of the main loop's frames carry another task's
# instruction (train.instruction_swap; labels unchanged), so the scene decides the task where
# it can (BENCHMARKS.md, "The rolling ball in view,
# swapped instructions"), and go_avoid's rolling ball waits in view.
# Since the eighth session (2026-12-15) the backbone reads only the image-summary token, not
# the 4x4 grid (backbone_grid: false; the 21-token prefill was 40% of a quart-online-10
# query's time), and only crawl's and go_avoid's frames are swapped (30% of them), as for
# quart-online-10 (BENCHMARKS.md, "A shorter prefix, swaps only where the scene decides").
# Since the tenth session (2026-12-15) its weights are averaged (ema_decay: 0.999) and it is
# told its latency (latency_input_steps: 50, half of its frames labelled a random 0-50 steps
# on: random_shift_share: 0.5), as quart-online-10 is: 0.61 / 0.58 / 0.37 under fuyu-8b against
# 0.66 / 0.60 / 0.38 before, go_avoid 0.38 / 0.42 / 0.38 against 0.28 / 0.30 / 0.32 (BENCHMARKS.md,
# "Telling the planner its latency").
# Since the twelfth session (2026-12-16) it trains as long as its 45 minutes allow (steps: 11000;
# on 2 cores max_minutes stops the main loop near step 10300, 48 min in all with pre-training):
# validation MAE told no latency 0.0148 against 0.0169 with 8000 steps, 0.68 / 0.62 / 0.42
# under fuyu-8b against 0.61 / 0.58 / 0.37 (BENCHMARKS.md, "Training longer" and "The
# baseline given its whole budget"), so the comparison does not rest on one side training longer.
# Since the fifteenth session (2026-12-16), as quart-online-10: bfloat16 autocast (train.precision)
# and the hue turn on crawl's frames (train.hue_share, hue_tasks); max_minutes now counts the whole
# run, so on 2 cores the budget stops it near step 10250 (45 min in all): 0.67 / 0.58 / 0.40 under
# fuyu-8b (BENCHMARKS.md, "Mixed precision and a hue turn").
# The same recipe as configs/vla_quart-online-10.yaml; quart-online-1 still uses the recipe
# of 2026-12-14; quart-online-5 that of the fifth session.
# Since the twenty-fourth session (2026-12-17) precision is auto: bf16 where the device has fast
# bf16 (the shipped runs' CPU had AMX), fp32 elsewhere (a CPU without bf16 units ran the
# quart-online-10 recipe at 1.3 steps/s in bf16 against 2.7 in fp32; BENCHMARKS.md, "The ACD
# decoder's first stage as a table").
# Since the thirtieth session (2026-12-18) the data's go_avoid has the row of three look-alike
# balls of which a drawn one rolls (tasks.go_avoid.DEFAULT_BALL_COUNT = 3, what tasks.collect now
# collects by default): the shipped planner was trained on it, within this file's 45-min budget
# on a CPU without bf16 units (BENCHMARKS.md, "The row of balls by default").
model:
  variant: quart
  hidden: 256
  layers: 4
  heads: 4
  text_encoder: minilm
  proprio_command: false
  proprio_velocity: false
  film: true
  image_summary: true
  backbone_grid: false
  latency_input_steps: 50
train:
  data: data/quard
  extra_data: [data/quard_dart]
  start_share: 0.3
  start_seconds: 1.0
  turn_weight: 1.0
  turn_pretrain_steps: 2500
  instruction_swap: 0.3
  instruction_swap_tasks: [crawl, go_avoid]
  target_shift_steps: 25
  random_shift_share: 0.5
  ema_decay: 0.999
  hue_share: 0.5
  hue_tasks: [crawl]
  precision: auto  # bf16 where the CPU / GPU has fast bf16 (the shipped runs: bf16), else fp32
  steps: 11000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  experiment: vla_quart
  export: vla/assets/quart.pt
