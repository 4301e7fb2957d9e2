scenario:
  n_cavs: 14
  n_slow: 7
  slow: {speed_min: 0.3, speed_max: 0.3}
