name: can_bus_off
description: >
  The rear module's CAN controller goes bus-off during the coast: its heartbeat, odometry and
  strips vanish from the bus; the vehicle controller brakes on the lost heartbeat.
# Outcome: emergency stop. Why: a node that is off the bus cannot report its own faults (the
# rear module raises the internal-pressure alarm) and the pose loses the wheel sensors and the
# strips; a heartbeat missing past its 200 ms timeout is a fault by design.
duration_s: 15
seed: 7
faults:
  - {at_s: 9.0, kind: can_bus_off, target: rear}
expect:
  emergency: true
  reason: heartbeat_lost
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 0.35
  max_brake_latency_s: 0.35
