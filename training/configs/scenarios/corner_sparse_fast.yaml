# A corner of the ranges the suite and the imitation traffic span (4-16 CAVs, 0-8 slow vehicles at 0.1-0.6 m/s):
# the fewest CAVs among the most slow vehicles, all at the fastest speed (0.6 m/s).
scenario:
  n_cavs: 4
  n_slow: 8
  slow: {speed_min: 0.6, speed_max: 0.6}
