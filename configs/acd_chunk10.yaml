# ACD tokenizer for chunks of 10 commands: 1 latent step x 3 codebooks = 3 tokens per chunk.
# K = 512 codes per codebook as in the paper; latent dim 256 (paper: 512) and 128 hidden
# channels keep an epoch to 10-35 s on 2 CPU cores (see BENCHMARKS.md).
# Three tokens, not the 2 x 2 = 4 shipped until the fiftieth session: an answer is one backbone step
# shorter, which puts quart-online-10's speed-up over quart above 25 with a margin on every CPU
# measured, and the chunk reconstructs with less than half the error (BENCHMARKS.md, "Three tokens
# per chunk" and "Three tokens per chunk, with near misses counted"). The shipped
# acd/assets/acd_chunk10.pt is this file's run on an AMD EPYC (fp32), stopped by max_minutes at
# epoch 72 of 85 (forty-ninth session).
model:
  chunk_len: 10
  latent_steps: 1
  dim: 256
  hidden: 128
  num_layers: 3
  kernel_size: 4
  num_quantizers: 3
  codebook_size: 512
train:
  data: data/quard
  epochs: 85
  batch_size: 1024
  lr: 1.0e-3
  weight_decay: 1.0e-4
  window_stride: 2
  max_minutes: 40.0
  experiment: acd_chunk10
  export: acd/assets/acd_chunk10.pt
