name: pressure_loss
description: >
  The cabin leaks (20 kPa/s) during the coast; the front module's BMP280 sees the cabin
  pressure below its limit and sends its emergency frame.
duration_s: 40
seed: 8
faults:
  - {at_s: 12.0, kind: pressure_loss, target: "env:cabin_pressure_pa", params: {rate_pa_per_s: 20000}}
expect:
  emergency: true
  reason: pressure_loss
  final_state: fault_latched
  max_detection_latency_s: 3.0
