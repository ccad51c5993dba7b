name: sensor_nack
description: >
  The rear module's BMP280 (internal pressure) stops acknowledging its I2C address for 0.5 s
  during the coast, then answers again: counted, ridden through, no emergency.
# Outcome: degraded but completed. Why: the driver counts every NACKed poll and keeps polling;
# after 10 failures in a row it reports the chip missing (health 3 in REAR_PRESSURE) and
# re-probes it at its 1 s configuration re-check, which finds it back. Meanwhile the FESTO
# SPTW measures the same internal pressure (the rear module's pressure alarm uses the
# sensors that are alive), so no safety function is lost and braking is not needed.
# Detection: the rear module's health watch records the BMP280 going stale at the first
# NACKed poll.
duration_s: 32
seed: 11
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 10.0, kind: sensor_nack, target: rear.bmp280, params: {duration_s: 0.5}}
expect:
  emergency: false
  final_state: stopped
  standstill: true
  contactors_open: false
  min_track_end_margin_m: 50
  max_detection_latency_s: 0.05
