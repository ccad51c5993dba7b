name: cell_internal_short
description: >
  A 0.05 ohm internal short (a hard short, ~66 A inside the cell) appears on HV cell 40 during
  the acceleration; the power node's cell-fault detector flags it at its next conversions (each
  cell against the other cells of its own monitor) and sends its emergency
  frame with the cell index; the pod brakes, stops and opens the HV contactors.
# Outcome: emergency stop. Why: an internal short heats the cell from inside and can lead to
# thermal runaway; nothing on the pod can isolate one cell, so the pack must be disconnected
# (contactors open) as soon as the pod stands still.
duration_s: 18
seed: 4
faults:
  - {at_s: 5.0, kind: cell_internal_short, target: "hv:40", params: {resistance_ohm: 0.05}}
expect:
  emergency: true
  reason: cell_internal_short
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 0.5
