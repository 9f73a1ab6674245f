# ACD tokenizer for chunks of 1 commands: 1 latent step(s) x 2 codebooks = 2 tokens per chunk.
# K = 512 codes per codebook as in the paper; latent dim 256 (paper: 512) and 128 hidden
# channels keep an epoch to 10-20 s on 2 CPU cores (see BENCHMARKS.md).
model:
  chunk_len: 1
  latent_steps: 1
  dim: 256
  hidden: 128
  num_layers: 3
  kernel_size: 4
  num_quantizers: 2
  codebook_size: 512
train:
  data: data/quard
  epochs: 60
  batch_size: 1024
  lr: 1.0e-3
  weight_decay: 1.0e-4
  window_stride: 2
  max_minutes: 15.0
  experiment: acd_chunk1
  export: acd/assets/acd_chunk1.pt
