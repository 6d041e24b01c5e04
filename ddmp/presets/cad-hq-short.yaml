# The quality schedule over the fewest iterations that reached the paper's AAD: the cad preset,
# 600 iterations, a linear warm-up of the learning rate over the first 50, a cosine decay to a
# tenth, and the output averaged (decay 0.98). Chosen on sharp-sphere and twelve among sixteen
# candidates (shorter schedules, larger and smaller rates, half-width networks, the fast preset's
# settings; studies/fewest/study.py, studies/fewest/results/fewest.md), then fitted unchanged on
# Table 1's CAD rows.
base: cad
iterations: 600
lr_warmup: 50
lr_schedule: cosine
lr_final: 0.1
output_ema: 0.98
# bf16 where the chip has it (AMX-BF16, or CUDA 8.0+); fp32 elsewhere, as the other quality presets
precision: auto
