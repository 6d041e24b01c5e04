# Opt-in fast mode for CAD models: the CAD weights, two fifths of the iterations (so that set-up and a
# busier machine still leave the run under half the reference's wall time), and a cosine decay of
# the learning rate to a tenth, which settles the fit that the constant-lr run keeps shaking.
k_pos: 3.0
k_lap: 0.0
k_nrm: 3.0
k_bnf: 4.0
k_con: 2.0
bnf_iterations: 5
iterations: 450
lr_schedule: cosine
lr_final: 0.1
