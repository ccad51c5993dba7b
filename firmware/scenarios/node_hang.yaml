name: node_hang
description: >
  The front module's firmware hangs (no frames at all, heartbeat included) during the coast;
  the lost brake feedback and heartbeat make the vehicle controller brake.
duration_s: 40
seed: 6
faults:
  - {at_s: 12.0, kind: node_hang, target: front}
expect:
  emergency: true
  reason: heartbeat_lost
  final_state: fault_latched
  max_detection_latency_s: 0.35
