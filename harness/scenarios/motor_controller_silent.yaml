name: motor_controller_silent
description: >
  The motor controller ECU goes silent (no replies, no heartbeat) while the pod accelerates;
  the vehicle controller must declare it lost and brake.
# Outcome: emergency stop. Why: propulsion that does not answer cannot be confirmed off; the
# vehicle brakes (the brakes overpower the motor's thrust) rather than fly on blind.
duration_s: 12
seed: 5
faults:
  - {at_s: 4.0, kind: motor_controller_silent, target: mc}
expect:
  emergency: true
  reason: motor_controller_lost
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 0.35
  max_brake_latency_s: 0.35
