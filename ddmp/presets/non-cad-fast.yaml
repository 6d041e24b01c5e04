# Opt-in fast mode for non-CAD models: the non-CAD weights, two fifths of the iterations (so that set-up and a
# busier machine still leave the run under half the reference's wall time), and a cosine
# decay of the learning rate to a tenth (as cad-fast does for the CAD weights).
k_pos: 3.0
k_lap: 4.0
k_nrm: 4.0
k_bnf: 4.0
k_con: 1.0
bnf_iterations: 1
iterations: 400
lr_schedule: cosine
lr_final: 0.1
