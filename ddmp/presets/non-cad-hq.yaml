# Quality mode for non-CAD models: the non-cad preset at the paper's 1000 iterations, a cosine decay
# of the learning rate to a tenth, and the output an exponential moving average (decay 0.98) of
# PosNet's positions; the same levers as cad-hq (studies/quality/results/quality.md).
base: non-cad
lr_schedule: cosine
lr_final: 0.1
output_ema: 0.98
# bf16 where the chip has it (AMX-BF16, or CUDA 8.0+); fp32 elsewhere (studies/bf16/results/bf16.md)
precision: auto
