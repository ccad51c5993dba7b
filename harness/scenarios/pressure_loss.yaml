name: pressure_loss
description: >
  The cabin leaks (20 kPa/s) during the coast; the front module's BMP280 sees the cabin
  pressure below its limit and sends its emergency frame.
# Outcome: emergency stop. Why: a cabin (pressure vessel) losing pressure in the tube's vacuum
# is a structural failure; the pod has no redundancy for a hull, so it stops.
duration_s: 17
seed: 8
faults:
  - {at_s: 9.0, kind: pressure_loss, target: "env:cabin_pressure_pa", params: {rate_pa_per_s: 20000}}
expect:
  emergency: true
  reason: pressure_loss
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 3.0
