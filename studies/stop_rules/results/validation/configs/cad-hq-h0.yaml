base: cad-hq
holdout: 0
precision: fp32
