name: nominal
description: >
  A clean run on the default 1250 m track: every node up, every sensor read, no faults.
duration_s: 80
seed: 1
track:
  length_m: 1250
  strip_spacing_m: 30.48
expect:
  emergency: false
  no_stale_samples: true
  no_node_crash: true
  frames_seen: [HB_NAV, HB_FRONT, HB_REAR, HB_VEHICLE, HB_POWER, FRONT_ENV]
