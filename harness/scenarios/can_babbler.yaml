name: can_babbler
description: >
  A controller babbles on the bus during the acceleration: a frame with identifier 0x001 (above
  every emergency frame) always pending, so it wins every arbitration and nothing else gets
  through. The vehicle controller loses every heartbeat and brakes on its own; the power node
  opens the HV contactors when the contactor command stops.
# Outcome: emergency stop. Why: with the bus jammed no node can report a fault and the vehicle
# controller cannot see the pose, the pads or the motor controller, so the pod must stop. The
# vehicle controller drives the brake valves by GPIO, not over CAN: on the lost heartbeats it
# applies the primary path at once and, with no pad confirmation arriving, the secondary path
# after 300 ms. The power node hears no VC_CONTACTOR_CMD for 1 s (it comes at 10 Hz) and opens
# the HV contactors itself (can_bus_fault). The pod stops (truth), but the vehicle controller
# has no speed source on a jammed bus, so it cannot confirm the standstill: it stays in
# emergency_braking with both brake paths held, which is the safe state it can reach.
duration_s: 16
seed: 16
faults:
  - {at_s: 8.0, kind: can_babbler, target: can0, params: {id: 0x001}}
expect:
  emergency: true
  reason: heartbeat_lost
  final_state: emergency_braking
  contactors_open: true
  standstill: true
  max_detection_latency_s: 0.35
  max_brake_latency_s: 0.35
