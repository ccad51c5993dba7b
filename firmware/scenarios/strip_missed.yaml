name: strip_missed
description: >
  Two strips in a row are missing from the tube (damaged tape). The estimator skips them
  without aliasing to the next strip: a completed run, no emergency.
duration_s: 80
seed: 10
faults:
  - {at_s: 12.0, kind: strip_missed, target: rear.strips, params: {count: 2}}
expect:
  emergency: false
  final_state: stopped
  min_track_end_margin_m: 50
