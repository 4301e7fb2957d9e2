# The densest mix of the suite: 16 CAVs and 8 slow vehicles (24 vehicles on the two 13-14 m lanes).
scenario:
  n_cavs: 16
  n_slow: 8
