# Blockers far slower than the CAVs (0.1-0.2 m/s): lane changes pay, following costs a lot.
scenario:
  n_cavs: 8
  n_slow: 4
  slow: {speed_min: 0.1, speed_max: 0.2}
