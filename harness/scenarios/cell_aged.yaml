name: cell_aged
description: >
  HV cell 63 is an aged cell (80 % of its capacity left, R0, R1 and R2 at 1.6 times the
  lot's) among healthy ones from power-on; a short clean run on the 400 m track. The power
  node's state-of-health report names cell 63 for its resistance.
# Outcome: reported, never taken for an internal short. Why: an aged cell is no emergency by
# itself (its resistance is within the detector's prior, docs/cell_faults.md); the BMS must
# see it and say which cell
# it is. Its resistance shows at the first current step of the launch; its capacity fade
# does not show in a run this short (capacity enters the voltage only through the SOC change
# times the flat LFP OCV slope), and the report says so (capacity_observed_cells 0).
# Detection: the SOH report's first flag of cell 63.
duration_s: 32
seed: 12
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 0.0, kind: cell_aged, target: "hv:63",
     params: {capacity_fraction: 0.8, resistance_factor: 1.6}}
expect:
  # reported, never taken for an internal short (docs/cell_faults.md)
  emergency: false
  standstill: true
  soh_flags: ["63:resistance_high"]
  max_detection_latency_s: 10.0
