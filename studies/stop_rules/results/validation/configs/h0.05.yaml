base: non-cad-hq
holdout: 0.05
precision: fp32
