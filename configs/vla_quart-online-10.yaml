# Planner variant quart-online-10 (QUART-Online: the shipped chunk-10 ACD tokenizer's 3 tokens per chunk of
# 10 commands) on the shared backbone:  python -m vla.train --config configs/vla_quart-online-10.yaml
# It reads data/quard and data/quard_dart (go_avoid with its row of three balls, the default):
#   python -m tasks.collect --out data/quard --tasks all --splits seen --episodes 100
#   python -m tasks.collect --out data/quard_dart --tasks all --splits seen --episodes 300 --noise 0.8 --seed-base 1000
# What each part of the recipe is for, with the BENCHMARKS.md section that measured it:
# - film, image_summary, turn_weight, turn_pretrain_steps, start_share, start_seconds: the image path is
#   conditioned on the instruction and pre-trained to tell which way the first turn goes, and a third of
#   every batch comes from episode starts ("Grounding the first turn"); extra_data: the DART-style
#   recovery episodes (same section).
# - target_shift_steps, latency_input_steps, random_shift_share: a frame is labelled with the expert's
#   commands from when its answer will run, and half of the frames with a random shift the planner is
#   told, so one planner serves any latency ("Latency-shifted labels", "Telling the planner its latency").
#   9: under fuyu-8b three tokens take 0.05 + 3 x 0.0375 = 0.1625 s, the 9th control step (10 for the four
#   tokens of the tokenizer shipped until the fiftieth session).
# - code_smoothing, code_neighbours: 30% of each token's target goes to the 8 codes of its codebook that
#   lie nearest it, so that a near miss costs less than a far one: with three tokens a token stands for a
#   whole chunk ("Three tokens per chunk, with near misses counted"; 0.3 since the fifty-second session, 0.2
#   before: "Near misses counted more, released").
# - proprio_velocity, proprio_command false: it cannot copy the motion it is already in ("Hiding the
#   measured velocity").
# - instruction_swap on crawl and go_avoid: 30% of those frames carry another task's instruction, so the
#   scene decides the task where it alone can; backbone_grid false: a 4-token prefix, quicker answers
#   ("A shorter prefix, swaps only where the scene decides").
# - ema_decay: the validated and exported weights are a moving average ("A weight average").
# - hue_share on crawl: crawl's bar colour is a nuisance ("Mixed precision and a hue turn").
# - precision auto: bf16 autocast where the device has fast bf16 units, fp32 elsewhere ("The ACD
#   decoder's first stage as a table"); max_minutes counts the whole run.
# - stop_head: the chunk's terminate flags come from a head on the BOS output ("A stop head");
#   text_encoder minilm+colour, colour_synonyms, colour_match: the named colour's RGB and a map of where
#   the image shows it, so that four training colours carry over to unseen ones ("A colour map").
# - steps 18000 within max_minutes 45 ("Training longer", "quart-online-10 on 18000 steps"): on an Intel Xeon
#   with AMX (bf16) all 18000 steps take 37.8 min; on a CPU without bf16 units (fp32) the budget stops the run
#   between steps 10000 and 14500, before its cosine schedule ends. The shipped vla/assets/quart-online-10.pt
#   is such a run: this file as it is, on an AMD EPYC (fp32), stopped by the budget at step 14222, the best
#   validation step 14000 exported (fifty-second session, "Near misses counted more, released"). In the
#   fiftieth and fifty-first sessions it was the code_smoothing-0.2 run stopped at step 13500 (13500 exported).
#   From the forty-fourth session to the forty-ninth the shipped file was the four-token run stopped at
#   12667 (step 12000); from the fortieth to the forty-third the one stopped at 11784 (step 11500). Until
#   then 13000 steps ("The released bar by default"), as configs/vla_quart-online-5.yaml and -1 ran until
#   the forty-fifth session (18000 since).
#   configs/vla_quart.yaml trains the baseline with the same recipe (11000 steps: its steps are dearer).
# - compile true (since the fifty-first session): the main loop's passes through torch.compile, about 7% quicker
#   steps on the AMD EPYC (fp32), the same validation curve step for step ("A compiled step, the cut step
#   validated, and near misses counted more"); the shipped file was trained with it.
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
  target_shift_steps: 9
  code_smoothing: 0.3
  code_neighbours: 8
  random_shift_share: 0.5
  ema_decay: 0.999
  colour_synonyms: 0.5
  hue_share: 0.5
  hue_tasks: [crawl]
  precision: auto  # bf16 where the CPU / GPU has fast bf16, else fp32 (the shipped run: fp32, an AMD EPYC)
  steps: 18000
  batch_size: 64
  eval_every: 500
  max_minutes: 45.0
  compile: true
  experiment: vla_quart-online-10
  export: vla/assets/quart-online-10.pt
