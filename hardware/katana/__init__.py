"""Neuronics Katana 6M180 arm: the KNI serial protocol (byte for byte), a transport over
anything `serial.serial_for_url` opens, the arm layer (calibrate, read, move, trajectories,
gripper, crash recovery), its kinematics (pure functions), a Zenoh node and its client.

Module map: `crc` (CRC-16/ARC), `errors` (the named failures), `protocol` (frames, one
encoder/decoder per command), `transport` (serial exchange with retry and one lock),
`model` (the arm model, loaded from `katana_6m180.toml`), `kinematics` (FK/IK/Jacobian),
`trajectory` (cubic segments in encoder ticks), `arm` (the driver), `keys` / `node` /
`client` (Zenoh), `__main__` (command line), `bench` (speed targets).
"""
