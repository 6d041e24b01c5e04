# Real scans (Sec. 4, Table 2): non-CAD weights, 50 iterations are enough for their lower noise.
k_pos: 3.0
k_lap: 4.0
k_nrm: 4.0
k_bnf: 4.0
k_con: 1.0
bnf_iterations: 1
iterations: 50
