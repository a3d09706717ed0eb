"""Stand-ins for the real robot, so that the real drivers are what tests and the simulated
robot exercise:

- `katana`: the Katana 6M180 master board and motors, speaking the KNI serial protocol on a
  pty or TCP port (``python -m sim_stubs.katana``; docs/katana.md, "Emulator");
- `base`: the Pioneer base, speaking ARCOS (``python -m sim_stubs.base``; docs/base.md);
- `physics`: the two-finger hand and an object set in MuJoCo, the lift-and-shake test;
- `world`: the simulated robot, one MuJoCo world that follows both emulators (docs/sim.md);
- `scene`, `objects`, `textures`, `camera`: the rendered table-top world and orbit renders
  (``python -m sim_stubs.camera``).

The emulators share no code with the drivers in hardware/: each has its own framing,
checksums, constants and models."""
