base: non-cad-hq
holdout: 0.1
holdout_rings: 2
holdout_normals: filled
precision: fp32
