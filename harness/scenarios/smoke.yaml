name: smoke
description: >
  Five seconds on the pad (no launch): every node boots, every device probes, every node's
  heartbeat and the housekeeping frames reach the bus. The quick check of an install.
duration_s: 5
seed: 1
profile:
  launch_at_s: null    # no launch: the pod stays on the pad
expect:
  emergency: false
  no_node_crash: true
  no_stale_samples: true
  frames_seen: [HB_NAV, HB_FRONT, HB_REAR, HB_VEHICLE, HB_POWER, HB_MC, FRONT_ENV, BMS_PACK]
