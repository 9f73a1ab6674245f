# Planner variant quart-online-10 on the shared backbone. Since 2026-12-15 (fourth session)
# trained to ground the instruction (BENCHMARKS.md, "Grounding the first turn"): the
# image-summary token with its auxiliary turn head, 2500 steps of first-turn pre-training
# of the image path, a third of every batch from episode starts, and the DART-style
# recovery data next to the clean episodes (collect it first:
#   python -m tasks.collect --out data/quard_dart --tasks all --splits seen --episodes 300 --noise 0.8 --seed-base 1000).
# Since the fifth session (2026-12-15) its labels are latency-shifted: the frame at step s is
# labelled with the expert's commands from s + 10 on, because under the fuyu-8b profile
# (0.2 s per query) that is when its answer is executed (BENCHMARKS.md, "Latency-shifted labels").
# Since the sixth session (2026-12-15) it does not see the measured base velocity and yaw rate
# (proprio_velocity: false) and trains twice as long (8000 steps; the export is the best
# validation step): with them the planner copied the motion it was in and walked past targets
# and into obstacles it could see (BENCHMARKS.md, "Hiding the measured velocity").
# Since the seventh session (2026-12-15): 15% of the main loop's frames carry another task's
# instruction (train.instruction_swap; labels unchanged), so the scene decides the task where
# it can (BENCHMARKS.md, "The rolling ball in view,
# swapped instructions"), and go_avoid's rolling ball waits in view.
# Since the eighth session (2026-12-15) the backbone reads only the image-summary token, not
# the 4x4 grid (backbone_grid: false; the 21-token prefill was 40% of a quart-online-10
# query's time), and only crawl's and go_avoid's frames are swapped (30% of them): there the scene alone decides; in the other tasks the text picks one of look-alike
# boards, gates, trays or objects, and a swap was label noise. BENCHMARKS.md, "A shorter
# prefix, swaps only where the scene decides" (it costs the rolling ball: 16 of 36 vs 28).
# Since the ninth session (2026-12-15) the validated, selected and exported weights are an
# exponential moving average (ema_decay 0.999): 0.86 / 0.84 / 0.58 against 0.82 / 0.81 / 0.56
# (BENCHMARKS.md, "A weight average"). quart's config does not average yet.
# Since the tenth session (2026-12-15) it is told its latency (latency_input_steps: 20, the
# answer's delay in control steps, clamped to 20) and half of its frames are labelled a random
# 0-20 steps on, told that shift (random_shift_share: 0.5): one planner for any latency. Told
# "none" it acts on the present: 0.83 without latency against 0.86 with fuyu-8b (0.79 vs 0.86
# before); 0.86 / 0.86 / 0.62 under fuyu-8b (BENCHMARKS.md, "Telling the planner its latency").
# Since the eleventh session (2026-12-16) it trains 13000 steps instead of 8000 (41.6 min in all
# on 2 cores, within the 45-min budget): validation MAE told no latency 0.0160 against 0.0223
# (quart's 0.0169), 0.91 / 0.89 / 0.60 under fuyu-8b (BENCHMARKS.md, "Training longer").
# Since the fourteenth session (2026-12-16) it is trained on a fresh run of configs/acd_chunk10.yaml
# (the shipped acd_chunk10.pt: MAE 0.0042 against 0.0049), with a stop head (model.stop_head: the
# decoded terminate flags come from a head on the BOS output, not the tokens: terminate error
# 0.041 -> 0.026), the colour prior with colour synonyms (model.text_encoder: minilm+colour,
# train.colour_synonyms: 0.5) and the colour map (model.colour_match: a 4th image channel showing
# where the image has the named colour): BENCHMARKS.md, "A stop head" and "A colour map".
# Since the fifteenth session (2026-12-16) it trains under bfloat16 autocast (train.precision: bf16,
# float32 weights: 36.7 min in all on 2 cores, within the 45 min that now count the whole run) and
# half of crawl's frames have their colours turned by a random hue (train.hue_share, hue_tasks:
# crawl's bar colour is a nuisance): 0.90 / 0.89 / 0.70 under fuyu-8b (crawl unseen_visual 0.80 ->
# 0.88); BENCHMARKS.md, "Mixed precision and a hue turn".
# quart (configs/vla_quart.yaml) uses the same recipe with 11000 steps since the twelfth
# session (as many as its 45 minutes hold); quart-online-1 still that of 2026-12-14; quart-online-5 that of the fifth session.
# Since the twenty-fourth session (2026-12-17) precision is auto: bf16 where the device has fast
# bf16 (the shipped runs' CPU had AMX), fp32 elsewhere (a CPU without bf16 units ran the
# quart-online-10 recipe at 1.3 steps/s in bf16 against 2.7 in fp32; BENCHMARKS.md, "The ACD
# decoder's first stage as a table").
# Since the thirtieth session (2026-12-18) the data's go_avoid has the row of three look-alike
# balls of which a drawn one rolls (tasks.go_avoid.DEFAULT_BALL_COUNT = 3, what tasks.collect now
# collects by default): the shipped planner was trained on it, within this file's 45-min budget
# on a CPU without bf16 units (BENCHMARKS.md, "The row of balls by default").
model:
  variant: quart-online-10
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
  target_shift_steps: 10
  random_shift_share: 0.5
  ema_decay: 0.999
  colour_synonyms: 0.5
  hue_share: 0.5
  hue_tasks: [crawl]
  precision: auto  # bf16 where the CPU / GPU has fast bf16 (the shipped runs: bf16), else fp32
  steps: 13000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  experiment: vla_quart-online-10
  export: vla/assets/quart-online-10.pt
