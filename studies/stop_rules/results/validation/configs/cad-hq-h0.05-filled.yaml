base: cad-hq
holdout: 0.05
holdout_normals: filled
precision: fp32
