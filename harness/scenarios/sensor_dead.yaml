name: sensor_dead
description: >
  The navigation controller's own IMU dies during the coast. Redundancy covers it (the rear
  module's IMU #2 and the wheel sensors remain): a degraded but completed run, no emergency.
# Outcome: degraded but completed. Why: the pose filter needs one acceleration source and one
# position source; IMU #2, the encoder, the tachometer and the strips remain, so losing IMU #1
# costs accuracy margin, not safety. An emergency would only follow once no position source
# is left (no_position_source). Detection: the navigation controller's health watch records the
# IMU going stale, then missing.
duration_s: 32
seed: 9
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 10.0, kind: sensor_dead, target: nav.bno055}
expect:
  emergency: false
  final_state: stopped
  standstill: true
  contactors_open: false
  min_track_end_margin_m: 50
  max_detection_latency_s: 0.05
