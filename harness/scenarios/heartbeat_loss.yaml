name: heartbeat_loss
description: >
  The rear module stops sending its heartbeat while the pod coasts; the vehicle controller
  must see it missing within 200 ms and run the emergency braking protocol.
# Outcome: emergency stop. Why: a missing heartbeat is the only sign of a node that died or
# lost its bus; the supervision cannot tell a silent heartbeat from a dead node, so it is a
# fault by design (timeout 200 ms, two beats).
duration_s: 15
seed: 2
faults:
  - {at_s: 9.0, kind: heartbeat_loss, target: rear}
expect:
  emergency: true
  reason: heartbeat_lost
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 0.35
  max_brake_latency_s: 0.4
