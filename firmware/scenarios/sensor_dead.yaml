name: sensor_dead
description: >
  The navigation controller's own IMU dies during the coast. Redundancy covers it (the rear
  module's IMU #2 and the wheel sensors remain): a degraded but completed run, no emergency.
duration_s: 80
seed: 9
faults:
  - {at_s: 12.0, kind: sensor_dead, target: nav.bno055}
expect:
  emergency: false
  final_state: stopped
  min_track_end_margin_m: 50
