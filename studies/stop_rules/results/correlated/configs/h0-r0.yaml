base: real-scan
holdout: 0
holdout_rings: 0
precision: fp32
