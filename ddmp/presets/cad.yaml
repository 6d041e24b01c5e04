# CAD models with sharp features (Sec. 3.5): K = (3, 0, 3, 4, 2), five bilateral passes.
k_pos: 3.0
k_lap: 0.0
k_nrm: 3.0
k_bnf: 4.0
k_con: 2.0
bnf_iterations: 5
iterations: 1000
