base: real-scan
holdout: 0.1
holdout_rings: 2
precision: fp32
