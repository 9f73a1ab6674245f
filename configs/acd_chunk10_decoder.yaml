# Decoder-only fine-tune of a chunk-10 ACD tokenizer (twenty-fifth session, 2026-12-17; an
# experiment, not shipped): the tokenizer's encoder and codebooks stay as they are, so every
# chunk keeps its tokens and the planners trained on them stay valid with the result; its
# decoder alone is trained further with a weighted L1 loss, the error the planners are scored
# by (the first training minimised the squared error). On the shipped tokenizer
# (train.decoder_from=acd/assets/acd_chunk10.pt, train.export=<elsewhere>): held-out MAE
# 0.0042 -> 0.0039 and quart-online-10's validation MAE 0.01478 -> 0.01449, but the closed loop
# lost go_avoid (0.68 / 0.66 / 0.80 -> 0.56 / 0.66 / 0.72): BENCHMARKS.md, "A decoder
# fine-tuned for the absolute error". The default parent is the run of configs/acd_chunk10.yaml.
model:
  chunk_len: 10
  latent_steps: 2
  dim: 256
  hidden: 128
  num_layers: 3
  kernel_size: 4
  num_quantizers: 2
  codebook_size: 512
train:
  data: data/quard
  decoder_from: runs/acd_chunk10/tokenizer.pt
  epochs: 20
  batch_size: 1024
  lr: 5.0e-5
  weight_decay: 1.0e-4
  window_stride: 2
  max_minutes: 20.0
  experiment: acd_chunk10_decoder
  export: runs/acd_chunk10_decoder/export.pt
