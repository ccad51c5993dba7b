name: node_hang
description: >
  The front module's firmware hangs (no frames at all, heartbeat included) during the coast;
  the lost brake feedback and heartbeat make the vehicle controller brake.
# Outcome: emergency stop. Why: the front module watches the cabin pressure and the battery-bay
# temperature and reports the brake-pad travel the emergency protocol confirms; a hung node
# does none of this. Its heartbeat times out (200 ms); with no pad confirmation the vehicle
# adds the secondary brake path after 300 ms.
duration_s: 15
seed: 6
faults:
  - {at_s: 9.0, kind: node_hang, target: front}
expect:
  emergency: true
  reason: heartbeat_lost
  final_state: fault_latched
  contactors_open: true
  standstill: true
  max_detection_latency_s: 0.35
  max_brake_latency_s: 0.35
