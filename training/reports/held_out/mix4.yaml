scenario:
  n_cavs: 5
  n_slow: 4
  slow: {speed_min: 0.4, speed_max: 0.5}
