# ACD tokenizer for chunks of 10 commands: 2 latent step(s) x 2 codebooks = 4 tokens per chunk.
# K = 512 codes per codebook as in the paper; latent dim 256 (paper: 512) and 128 hidden
# channels keep an epoch to 10-20 s on 2 CPU cores (see BENCHMARKS.md).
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
  epochs: 85
  batch_size: 1024
  lr: 1.0e-3
  weight_decay: 1.0e-4
  window_stride: 2
  max_minutes: 40.0
  experiment: acd_chunk10
  export: acd/assets/acd_chunk10.pt
