name: tab_loosening
description: >
  The tab of HV cell 17 works loose during the launch: from 2 s its series resistance grows
  by 0.6 mOhm per second up to 3 mOhm; a short run on the 400 m track. The power node's
  connection check names cell 17.
# Outcome: reported, never taken for an internal short. Why: a loose tab drops voltage in
# proportion to the current (a short does at rest too); the cell-fault detector's window
# follows the current and it reports a connection, not a short (docs/cell_faults.md); the
# BMS must see a resistance that grows
# while the pod runs -- a connection, not an aged cell -- and say which cell. It shows only
# while current flows (the launch).
# Detection: the SOH report's first connection flag of cell 17.
duration_s: 32
seed: 13
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 2.0, kind: tab_loosening, target: "hv:17",
     params: {rate_ohm_per_s: 6.0e-4, max_ohm: 3.0e-3}}
expect:
  # reported, never taken for an internal short (docs/cell_faults.md)
  emergency: false
  standstill: true
  soh_flags: ["17:connection"]
  max_detection_latency_s: 10.0
