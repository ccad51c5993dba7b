name: encoder_frame_errors
description: >
  Interference on the SSI line corrupts the absolute encoder's frames for 2 s during the
  coast: every bad frame is counted and dropped; a degraded but completed run, no emergency.
# Outcome: degraded but completed. Why: the driver's frame checks (start bit, parity, monoflop
# bit) reject each corrupted frame (counted in the encoder's errors, the sample stale); after
# 10 in a row it reports the encoder missing and re-probes it at its 1 s re-check, which finds
# it back once the interference is gone. While the encoder is out the navigation controller
# runs on the tachometer (velocity), the IMUs and the strips (position fixes every 30.48 m),
# so the position stays within centimetres and braking is not needed.
# Detection: the rear module's health watch records the encoder going stale at the first bad
# frame.
duration_s: 32
seed: 13
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 10.0, kind: encoder_frame_errors, target: rear.encoder, params: {duration_s: 2.0}}
expect:
  emergency: false
  final_state: stopped
  standstill: true
  contactors_open: false
  min_track_end_margin_m: 50
  max_detection_latency_s: 0.05
