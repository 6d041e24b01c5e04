# Opt-in fast mode for CAD models: the cad preset, 450 iterations, and a cosine decay of the
# learning rate to a tenth, which settles the fit that the constant-lr run keeps shaking.
# 500 iterations left no room under half the reference's wall time; at 400, block's AAD was within
# 0.2 deg of its reference for seed 0 but not seed 1 (studies/fast_mode/results/400it).
base: cad
iterations: 450
lr_schedule: cosine
lr_final: 0.1
# bf16 where the chip has it (AMX-BF16, or CUDA 8.0+); fp32 elsewhere. Within 0.05 deg of fp32 on fandisk
# and block, cad-fast and cad, one seed each (studies/bf16/results/bf16.md).
precision: auto
