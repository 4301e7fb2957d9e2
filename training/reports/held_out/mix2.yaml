scenario:
  n_cavs: 15
  n_slow: 5
  slow: {speed_min: 0.2, speed_max: 0.55}
