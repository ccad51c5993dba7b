name: can_bus_off
description: >
  The rear module's CAN controller goes bus-off during the coast: its heartbeat, odometry and
  strips vanish from the bus; the vehicle controller brakes on the lost heartbeat.
duration_s: 40
seed: 7
faults:
  - {at_s: 12.0, kind: can_bus_off, target: rear}
expect:
  emergency: true
  reason: heartbeat_lost
  final_state: fault_latched
  max_detection_latency_s: 0.35
