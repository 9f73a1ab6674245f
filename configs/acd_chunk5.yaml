# ACD tokenizer for chunks of 5 commands: 1 latent step(s) x 2 codebooks = 2 tokens per chunk.
model:
  chunk_len: 5
  latent_steps: 1
  dim: 512
  num_quantizers: 2
  codebook_size: 512
train:
  data: data/quard
  epochs: 50
  batch_size: 1024
  lr: 3.0e-4
  weight_decay: 1.0e-4
  experiment: acd_chunk5
  export: acd/assets/acd_chunk5.pt
