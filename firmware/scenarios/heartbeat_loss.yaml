name: heartbeat_loss
description: >
  The rear module stops sending its heartbeat while the pod coasts; the vehicle controller
  must see it missing within 200 ms and run the emergency braking protocol.
duration_s: 40
seed: 2
faults:
  - {at_s: 15.0, kind: heartbeat_loss, target: rear}
expect:
  emergency: true
  reason: heartbeat_lost
  final_state: fault_latched
  contactors_open: true
  max_detection_latency_s: 0.35
  max_brake_latency_s: 0.4
