name: sensor_stuck
description: >
  The rear module's BNO055 (IMU #2) freezes during the coast: its output registers stop
  changing. Detected as stuck and set aside; a degraded but completed run, no emergency.
# Outcome: degraded but completed. Why: the driver flags 50 identical bursts in a row (0.5 s at
# 100 Hz; a live chip's noise never repeats) as stuck, the rear module sends health 2 (suspect)
# in REAR_IMU, and the navigation controller drops that IMU's acceleration and orientation.
# Its own IMU #1, the encoder, the tachometer and the strips still cover the pose, so the pod
# keeps a good position estimate and no safety function is lost.
# Detection: the rear module's health watch records the suspect code.
duration_s: 32
seed: 12
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 10.0, kind: sensor_stuck, target: rear.bno055}
expect:
  emergency: false
  final_state: stopped
  standstill: true
  contactors_open: false
  min_track_end_margin_m: 50
  max_detection_latency_s: 0.6
