scenario:
  n_cavs: 9
  n_slow: 3
  slow: {speed_min: 0.3, speed_max: 0.5}
