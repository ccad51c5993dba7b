name: nominal
description: >
  A clean run on the default 1250 m track: arm, launch, accelerate at 4 m/s^2 to 25 m/s,
  coast, brake at the braking point and stop before the planned stop point; every node up,
  every sensor read, no faults.
duration_s: 80
seed: 1
track:
  length_m: 1250
  strip_spacing_m: 30.48
expect:
  emergency: false
  final_state: stopped
  min_track_end_margin_m: 50
  contactors_open: false
  no_stale_samples: true
  no_node_crash: true
  max_bus_load_pct: 40
  # the power node's HV SOC against the plant's truth (docs/bms.md). The pack it reports
  # (the weakest cell's lower bound) must never read above the true weakest cell. The
  # per-cell figures bound what rest voltages on the flat top of the LFP plateau allow at
  # boot (the monitor's 1 mV per-input offsets are 3-10 % SOC there): measured RMSE 3.8-4.5 %,
  # largest error 8.9-10.7 % over seeds 1-2; reaching 1 % needs a stored SOC or a knee.
  soc_max_overestimate_pct: 1.0
  soc_max_rmse_pct: 6.0
  soc_max_error_pct: 15.0
  soh_flags: []
  frames_seen: [HB_NAV, HB_FRONT, HB_REAR, HB_VEHICLE, HB_POWER, HB_MC, FRONT_ENV,
                FRONT_BRAKE_GAP, REAR_ODOMETRY, REAR_STRIP, REAR_IMU, REAR_IMU_QUAT,
                REAR_PRESSURE, NAV_POSE, NAV_POSE_PAPER, NAV_ATTITUDE, NAV_STATUS, VC_STATE,
                VC_MOTOR_CMD, VC_MC_POLL, VC_BRAKE_CMD, VC_CONTACTOR_CMD, MC_STATUS, MC_POWER,
                BMS_PACK, BMS_CELL_STATS, BMS_TEMP, BMS_STATUS, BMS_CELL_V, BMS_LV, BASE_CMD]
