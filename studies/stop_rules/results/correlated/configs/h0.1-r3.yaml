base: real-scan
holdout: 0.1
holdout_rings: 3
precision: fp32
