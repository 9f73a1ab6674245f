# Planner variant quart (the QUART baseline: 256 bins per command dimension, 12 tokens per command, one
# command per answer) on the shared backbone, with quart-online-10's recipe so that the comparison is of
# the action vocabularies alone:  python -m vla.train --config configs/vla_quart.yaml
# It reads data/quard and data/quard_dart, as configs/vla_quart-online-10.yaml says.
# What each part of the recipe is for, with the BENCHMARKS.md section that measured it:
# - film, image_summary, turn_weight, turn_pretrain_steps, start_share, start_seconds: the image path is
#   conditioned on the instruction and pre-trained to tell which way the first turn goes, and a third of
#   every batch comes from episode starts ("Grounding the first turn"); extra_data: the DART-style
#   recovery episodes (same section).
# - target_shift_steps, latency_input_steps, random_shift_share: a frame is labelled with the expert's
#   commands from when its answer will run, and half of the frames with a random shift the planner is
#   told, so one planner serves any latency ("Latency-shifted labels", "Telling the planner its latency").
# - proprio_velocity, proprio_command false: it cannot copy the motion it is already in ("Hiding the
#   measured velocity").
# - instruction_swap on crawl and go_avoid: 30% of those frames carry another task's instruction, so the
#   scene decides the task where it alone can; backbone_grid false: a 4-token prefix, quicker answers
#   ("A shorter prefix, swaps only where the scene decides").
# - ema_decay: the validated and exported weights are a moving average ("A weight average").
# - hue_share on crawl: crawl's bar colour is a nuisance ("Mixed precision and a hue turn").
# - precision auto: bf16 autocast where the device has fast bf16 units, fp32 elsewhere ("The ACD
#   decoder's first stage as a table"); max_minutes counts the whole run.
# - target_shift_steps 25, latency_input_steps 50: under fuyu-8b a 12-token answer takes 0.5 s, 25 control
#   steps; the baseline is trained for the latency it runs under, as quart-online-10 is for its own.
# - no stop head and no colour inputs (quart-online-10 has them).
# - steps 11000 within max_minutes 45 ("The baseline given its whole budget"). The shipped vla/assets/quart.pt
#   is this file as it is on the data of go_avoid's released bar, on an Intel Xeon with AMX (bf16): all 11000
#   steps in 39.6 min, step 11000 exported ("The released bar by default"); on a CPU without bf16 units the
#   budget stopped the same recipe at step 8540 ("The row of balls by default").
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
  precision: auto  # bf16 where the CPU / GPU has fast bf16, else fp32 (the shipped run: bf16)
  steps: 11000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  compile: true  # since the fifty-first session; the shipped file trained eagerly (BENCHMARKS.md, "A compiled step")
  experiment: vla_quart
  export: vla/assets/quart.pt
