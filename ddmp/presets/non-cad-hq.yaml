# Quality mode for non-CAD models: the non-cad preset at the paper's 1000 iterations, a cosine decay
# of the learning rate to a tenth, and the output an exponential moving average (decay 0.98) of
# PosNet's positions; the same levers as cad-hq (studies/quality/results/quality.md).
base: non-cad
lr_schedule: cosine
lr_final: 0.1
output_ema: 0.98
# bf16 where the chip has it (AMX-BF16, or CUDA 8.0+); fp32 elsewhere (studies/bf16/results/bf16.md)
precision: auto
# Stop where the output's residual against the input has passed white: its correlation between
# neighbouring vertices at most -0.065 (the networks have begun to fit the noise). Chosen on four
# organic fits, within 0.01 deg of each curve's best, 48 % of the iterations saved on average
# (studies/stop_rules/); --no-early-stop fits all 1000.
stop_rule: whiteness
stop_window: 10
stop_tol: -0.065
