base: real-scan
holdout: 0.05
holdout_rings: 3
precision: fp32
