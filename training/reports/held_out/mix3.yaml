scenario:
  n_cavs: 13
  n_slow: 8
  slow: {speed_min: 0.25, speed_max: 0.6}
