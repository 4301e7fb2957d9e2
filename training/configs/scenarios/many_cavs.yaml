# Mostly CAVs (12) and few slow vehicles: the CAVs are each other's traffic.
scenario:
  n_cavs: 12
  n_slow: 2
  slow: {speed_min: 0.3, speed_max: 0.4}
