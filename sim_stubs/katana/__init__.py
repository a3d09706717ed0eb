"""Katana 6M180 emulator speaking the KNI serial protocol byte for byte, so that a driver
(this project's, or the vendor's KNI library) runs against it unchanged. It shares no code
with the driver in hardware/: its framing, CRC, constants, spline evaluation and encoder
model are its own (docs/katana.md, "Emulator").

    python -m sim_stubs.katana --pty            # prints the pty path on its first line
    python -m sim_stubs.katana --tcp 7001       # serves socket://127.0.0.1:7001

Modules: `constants` (wire values), `framing` (CRC-16/ARC, frames, the 3-byte error frame,
the error text), `spline` (motions: constant-speed moves, polynomial segments), `encoders`
(the arm description, ticks ↔ angles), `motor` (one motor: true position, encoder offset,
obstacles, stalls), `firmware` (`KatanaFirmware`: the master board's commands and the
simulated world's API), `servers` (pty and TCP), `cli`, `probe` (a minimal client for
tests).

From Python::

    fw = KatanaFirmware(time_scale=1.0, calibrated=True)
    path = fw.serve_pty()            # or port = fw.serve_tcp(0)
    fw.motor_encoders(); fw.joint_angles(); fw.block_motor(5, -2000); fw.crash_motor(1)
    fw.now(); fw.close()
"""

from .encoders import KATANA_6M180, ArmSpec, JointSpec
from .firmware import EmulatorState, Faults, KatanaEmulator, KatanaFirmware
from .framing import FrameParser, crc16_arc, error_frame, error_text, reply_frame, request_frame
from .servers import PtyServer, Server, TcpServer

__all__ = [
    "KATANA_6M180",
    "ArmSpec",
    "EmulatorState",
    "Faults",
    "FrameParser",
    "JointSpec",
    "KatanaEmulator",
    "KatanaFirmware",
    "PtyServer",
    "Server",
    "TcpServer",
    "crc16_arc",
    "error_frame",
    "error_text",
    "reply_frame",
    "request_frame",
]
