"""Vehicle controller logic: state machine, speed profile and braking trigger, emergency
braking protocol. Pure logic on injected time; the node in ``firmware/nodes/vehicle.py``
wires it to CAN and the brake valves."""
