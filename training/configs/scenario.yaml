# The default scenario (the paper's evaluation setting), in lab metres and seconds.
# Every key is optional; see comocavs_sumo/base/config.py for the meaning of each.
scenario:
  n_cavs: 6
  n_slow: 3
  dt: 0.1
  seed: 0
  cav:
    length: 0.22
    width: 0.107
    lf: 0.075
    lr: 0.075
    v_min: 0.0
    v_max: 1.0
    steer_max: 0.5410520681182421   # 31 degrees
    accel_limit: 5.0                # m/s^2, null disables
    steer_rate_limit: 1.5707963267948966  # pi/2 rad/s, null disables
  slow:
    speed_min: 0.2
    speed_max: 0.4
    side_by_side_gap: 1.0
  sumo:
    lateral_resolution: null        # 0.05 turns SUMO's sublane model on
    move_match_radius: 2.0          # m: where moveToXY looks for a moved CAV's lane (10 = SUMO's default, ~30 % slower)
    partial_lanes: true             # SUMO registers a moved CAV in every lane its turned box reaches into
  sumo_driver:                      # only for the sumo-lc2013 / sumo-sl2015 baselines
    accel: 1.5
    decel: 2.0
    tau: 0.5                        # s
    min_gap: 0.10
    max_speed_lat: 0.2              # m/s (SL2015)
    lane_change_duration: 0.75      # s (LC2013)
    sl2015_lateral_resolution: 0.05 # used when sumo.lateral_resolution is null
    lc_speed_gain: null             # LC2013's / SL2015's own parameters; null: SUMO's defaults
    lc_assertive: null              #   (sumo-lc2013-tuned sets them from training/configs/lc2013_tuned.yaml)
    lc_cooperative: null
    lc_speed_gain_lookahead: null   # s
