# LC2013's parameters for sumo-lc2013-tuned: trial 8 of `comocavs tune-lc2013 --trials 24 --json training/reports/lc2013_search.json --markdown training/reports/lc2013_search.md`
# (speed 1.162 x the default LC2013's over the scenarios; collisions above the default's: 0.00). tau in s, min_gap in lab m.
sumo_driver:
  tau: 0.7883418371490853
  min_gap: 0.05903382074439048
  lc_speed_gain: 3.3338335772283383
  lc_assertive: 3.6825514784726376
  lc_cooperative: 0.2103825610738409
  lc_speed_gain_lookahead: 0.6446314882742665
