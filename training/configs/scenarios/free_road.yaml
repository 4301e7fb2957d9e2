# Few CAVs and no background traffic: how fast a controller drives when nothing is in the way.
scenario:
  n_cavs: 4
  n_slow: 0
