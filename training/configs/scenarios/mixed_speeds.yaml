# Background traffic of every speed (0.1-0.6 m/s), so gaps open and close at different rates.
scenario:
  n_cavs: 10
  n_slow: 5
  slow: {speed_min: 0.1, speed_max: 0.6}
