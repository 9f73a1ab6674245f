# Planner variant quart-online-5 on the shared backbone (same data, same size, same schedule).
model:
  variant: quart-online-5
  hidden: 256
  layers: 4
  heads: 4
  text_encoder: minilm
train:
  data: data/quard
  steps: 3000
  batch_size: 64
  max_minutes: 45.0
  experiment: vla_quart-online-5
  export: vla/assets/quart-online-5.pt
