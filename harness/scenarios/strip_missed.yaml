name: strip_missed
description: >
  Two strips in a row are missing from the tube (damaged tape). The estimator skips them
  without aliasing to the next strip: a completed run, no emergency.
# Outcome: degraded but completed. Why: strips only re-calibrate the position; the encoder and
# the tachometer carry it between them, and a strip is associated only inside a window around
# its expected position, so a missing one is counted as missed, never matched to its
# neighbour. Detection: the moment the estimator declares each strip missed (its expected
# position passed by more than the association window).
duration_s: 32
seed: 10
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 10.0, kind: strip_missed, target: rear.strips, params: {count: 2}}
expect:
  emergency: false
  final_state: stopped
  standstill: true
  contactors_open: false
  min_track_end_margin_m: 50
  max_detection_latency_s: 5.0
