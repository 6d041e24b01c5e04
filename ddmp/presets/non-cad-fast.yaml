# Opt-in fast mode for non-CAD models: the non-cad preset, 450 iterations, and a cosine decay of
# the learning rate to a tenth (as cad-fast does for the CAD weights). 400 iterations
# left ankylosaurus 0.25 deg above its reference (studies/fast_mode/results/400it); 450 still leaves room
# under half the reference's wall time for set-up and a busier machine.
base: non-cad
iterations: 450
lr_schedule: cosine
lr_final: 0.1
# bf16 where the chip has it (AMX-BF16, or CUDA 8.0+); fp32 elsewhere. On fertility with this preset bf16
# ended 0.01 deg below fp32, one seed (studies/bf16/results/bf16.md).
precision: auto
# non-cad-hq's stop (the residual's neighbour correlation at most -0.065), measured on the same four
# organic fits with this preset: within 0.03 deg of each curve's best, never above the fixed 450;
# it saves 14 % on average, most where the noise is high and the curve turns before 450
# (studies/stop_rules/); --no-early-stop fits all 450.
stop_rule: whiteness
stop_window: 10
stop_tol: -0.065
