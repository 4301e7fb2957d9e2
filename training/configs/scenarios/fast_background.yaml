# Background traffic nearly as fast as the CAVs (0.5-0.6 m/s): overtaking gains little and risks more.
scenario:
  n_cavs: 8
  n_slow: 6
  slow: {speed_min: 0.5, speed_max: 0.6}
