# Non-CAD models (Sec. 3.5): K = (3, 4, 4, 4, 1), one bilateral pass. The default preset.
k_pos: 3.0
k_lap: 4.0
k_nrm: 4.0
k_bnf: 4.0
k_con: 1.0
bnf_iterations: 1
iterations: 1000
