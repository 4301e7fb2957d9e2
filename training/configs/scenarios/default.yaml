# The default scenario (the paper's evaluation setting): 6 CAVs, 3 slow vehicles at 0.2-0.4 m/s.
# A suite scenario sets only what differs from the defaults (comocavs_sumo/base/config.py).
scenario: {}
