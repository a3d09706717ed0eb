"""Neuronics Katana 6M180 arm: the KNI serial protocol (byte for byte, docs/katana.md), a
transport over anything `serial.serial_for_url` opens, the arm layer (calibrate, read,
move, trajectories, gripper, crash recovery, a stop that is confirmed by reading back),
its kinematics (pure functions), a Zenoh node and its client (docs/API.md).

Module map: `crc` (CRC-16/ARC), `errors` (the named failures), `protocol` (frames, one
encoder/decoder per command), `transport` (serial exchange with retry, the firmware error
frame, one lock), `model` (the arm model, loaded from `katana_6m180.toml`), `kinematics`
(FK/IK/Jacobian), `trajectory` (cubic segments in encoder ticks), `arm` (the driver),
`keys` / `node` (package: validation, execution, device, watchdog, server, CLI) /
`client` (Zenoh), `__main__` (command line), `bench` (speed and safety targets).
`reach` (the arm's reach term for the planner) is the F3 wiring.
"""
