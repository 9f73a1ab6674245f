# Smoke-test preset: tiny ACD on synthetic sequences, a couple of epochs.
model:
  chunk_len: 5
  latent_steps: 1
  dim: 32
  hidden: 32
  num_layers: 2
  codebook_size: 16
train:
  data: data/none
  synthetic_episodes: 6
  epochs: 2
  batch_size: 256
  window_stride: 2
  experiment: acd_quick
