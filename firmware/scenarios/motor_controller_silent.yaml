name: motor_controller_silent
description: >
  The motor controller ECU goes silent (no replies, no heartbeat) while the pod accelerates;
  the vehicle controller must declare it lost and brake.
duration_s: 30
seed: 5
faults:
  - {at_s: 4.0, kind: motor_controller_silent, target: mc}
expect:
  emergency: true
  reason: motor_controller_lost
  final_state: fault_latched
  contactors_open: true
  max_detection_latency_s: 0.35
