# Latency profiles for the closed-loop evaluation: L = scale * (prefill_s + tokens * per_token_s).
# fuyu-8b reproduces the paper's rates for an 8B MLLM: QUART's 12 tokens per query take
# 0.05 + 12 * 0.0375 = 0.50 s (2 Hz); QUART-Online-10's 3 ACD tokens take 0.05 + 3 * 0.0375
# = 0.1625 s (6 Hz queries, 10 commands each: the 50 Hz controller rate kept; the 4 tokens shipped
# until the fiftieth session took 0.20 s, 5 Hz).
# Add your own profiles here (e.g. a measured GPU deployment).
profiles:
  fuyu-8b:
    prefill_s: 0.05
    per_token_s: 0.0375
  fuyu-8b-fast-gpu:
    prefill_s: 0.02
    per_token_s: 0.015
