# Few CAVs behind many slow vehicles (8 at 0.2-0.3 m/s): both lanes often blocked.
scenario:
  n_cavs: 6
  n_slow: 8
  slow: {speed_min: 0.2, speed_max: 0.3}
