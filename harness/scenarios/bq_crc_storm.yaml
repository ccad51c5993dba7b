name: bq_crc_storm
description: >
  A CRC storm on HV monitor bq3 (90 % of its I2C reads corrupted) that does not end: the
  pack's cells 24..35 go unmonitored, the power node declares bms_crc_failure after its 1.5 s
  tolerance, and the pod brakes, stops and opens the HV contactors.
# Outcome: emergency stop. Why: every corrupted read is caught by the CRC-8, counted and
# retried (3 retries); an occasional bad frame is ridden through. But a storm this heavy fails
# most reads even after the retries, so bq3's 12 cells go without a voltage or temperature
# reading: over- and under-voltage, over-temperature and internal shorts on those cells could
# no longer be seen. A monitor silent for longer than monitor_lost_s (1.5 s) is therefore a
# fault (bms_crc_failure, detail = first cell of the monitor). While the monitor is stale its
# old readings are kept out of the cell-fault detector, so no false internal short is flagged.
# Detection: the power node's health watch sees bq3 stale at the first failed read; the
# emergency follows at the tolerance.
duration_s: 16
seed: 14
faults:
  - {at_s: 8.0, kind: bq_crc_storm, target: power.bq3, params: {probability: 0.9}}
expect:
  emergency: true
  reason: bms_crc_failure
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 0.3
  max_brake_latency_s: 1.8
