name: over_temperature
description: >
  An HV cell next to a thermistor overheats (a failing cell dissipating 3 kW); the power node
  sees it on the BQ76940 thermistor, sends its emergency frame, and the pod brakes and stops
  with the contactors open.
# Outcome: emergency stop. Why: a cell above its temperature limit (60 C) is on its way to
# thermal runaway; the pack must be disconnected once the pod stands still.
duration_s: 24
seed: 3
faults:
  - {at_s: 8.0, kind: over_temperature, target: "hv:0", params: {heat_w: 3000}}
expect:
  emergency: true
  reason: over_temperature
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 15.0
