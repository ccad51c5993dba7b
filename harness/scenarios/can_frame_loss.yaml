name: can_frame_loss
description: >
  Just after the launch, the bus loses 0.3 % of all frames at random (a marginal connector):
  every receiver notices the gaps in the rolling counters, no timeout fires; a degraded but
  completed run, no emergency.
# Outcome: degraded but completed. Why: the supervision is built to tolerate isolated losses.
# A heartbeat (10 Hz) is only lost after its 200 ms timeout, i.e. after two beats in a row
# went missing; the pose (100 Hz) after 200 ms, the contactor command (10 Hz) after 1 s. At a
# loss probability p a run of N heartbeats trips with probability about N p^2: ~1 % for this
# 30 s run (N ~ 1450) at p = 0.003, while single losses happen every few seconds. The vehicle
# controller counts each gap in the counters of the heartbeats, NAV_POSE, FRONT_BRAKE_GAP and
# MC_STATUS (frames_missed in its node detail). A bus losing frames in bursts, or at a rate
# where two in a row become likely, ends in heartbeat_lost: see heartbeat_loss and
# can_bus_off.
# Detection: the first counter gap a receiver saw after the injection.
duration_s: 32
seed: 15
track: {length_m: 400}
profile: {top_speed_mps: 15.0, stop_margin_m: 60}
faults:
  - {at_s: 2.5, kind: can_frame_loss, target: can0, params: {probability: 0.003}}
expect:
  emergency: false
  final_state: stopped
  standstill: true
  contactors_open: false
  min_track_end_margin_m: 50
  max_detection_latency_s: 10.0
