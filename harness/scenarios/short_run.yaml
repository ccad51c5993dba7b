name: short_run
description: >
  A short clean run for quick checks and the hybrid (--can) kernel test: a 120 m track,
  launch at 2 s, accelerate at 4 m/s^2 to 8 m/s, coast, brake and stop before the planned
  stop point 40 m before the end; no faults.
duration_s: 17
seed: 3
track:
  length_m: 120
  strip_spacing_m: 30.48
profile:
  launch_at_s: 2.0
  accel_mps2: 4.0
  top_speed_mps: 8.0
  brake_decel_mps2: 8.0
  stop_margin_m: 40
expect:
  emergency: false
  final_state: stopped
  min_track_end_margin_m: 30
  contactors_open: false
  no_node_crash: true
  frames_seen: [HB_NAV, HB_FRONT, HB_REAR, HB_VEHICLE, HB_POWER, HB_MC, NAV_POSE,
                VC_STATE, VC_MOTOR_CMD, MC_STATUS, BMS_PACK, BASE_CMD]
