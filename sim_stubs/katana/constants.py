"""Wire constants of the Katana master board as the emulator understands them (docs/katana.md,
"Emulator"), written down here on their own so that the emulator can disagree with a driver
that got one of them wrong."""

from __future__ import annotations

NUM_MOTORS = 6
START = 0x01  # first byte of every request frame
ADDRESS = 0x18  # 24: the master board

# the firmware's error reply and the error-text request that follows it
ERROR_FLAG = 192  # a refused command is answered with the 3 bytes 192, CRC_hi, CRC_lo
ERROR_TEXT_FLAG = 193
ERROR_TEXT_REQUEST = bytes((0, 0, 0, ERROR_TEXT_FLAG))  # sent raw by KNI, framed by others
ERROR_TEXT_CHARS = 51  # reply: 193, command, code, axis, 51 text bytes (+ CRC = 57 bytes)

# error codes (signed) the emulator reports in the error text
ERR_NOT_CALIBRATED = -1
ERR_BAD_ARGUMENT = -2
ERR_BUSY = -3
ERR_COLLISION = -10
ERR_UNKNOWN_COMMAND = -13

# `C` motor command flags (byte 2) and the SID bit that sets the actual position
FLAG_OFF = 0
FLAG_CALIBRATE = 4
FLAG_FREEZE = 8
FLAG_ON = 24
FLAG_CLEAR_MOVEBUFFER = 32
SID_ACTUAL = 0x80

# motor status flags (msf)
MSF_MECH_STOP = 1
MSF_CALIBRATING = 4
MSF_IDLE = 8
MSF_MOVING = 16
MSF_CRASHED = 40
MSF_POLY_DONE = 88

# trajectory flags
MORE_HOLD = 2  # `H` moreflag: buffer, do not start yet
EXACT_NO_GRIPPER = 2  # `H` exactflag bit: the gripper column is ignored

# `S` sub-commands the emulator acts on; 240 + k reads back block k
S_SPEED_LIMITS = 3
S_CRASH_LIMIT = 5
S_READ_BACK = 240

# sizes of the reply payloads (without the CRC), by command byte
REPLY_LEN = {
    ord("B"): 3,
    ord("Z"): 1,
    ord("Y"): 84,
    ord("C"): 3,
    ord("D"): 8,
    ord("N"): 13,
    ord("E"): 18,
    ord("V"): 13,
    ord("G"): 2,
    ord("G") + 128: 2,
    ord("H"): 3,
    ord("A"): 2,
    ord("S"): 6,
}
# sizes of the request payloads, by command byte (what KNI sends)
REQUEST_LEN = {
    ord("B"): 1,
    ord("Z"): 1,
    ord("Y"): 1,
    ord("C"): 5,
    ord("D"): 2,
    ord("N"): 3,
    ord("E"): 2,
    ord("V"): 3,
    ord("G"): 14,
    ord("G") + 128: 3,
    ord("H"): 75,
    ord("A"): 3,
    ord("S"): 6,
}

TICK = 0.01  # s: the firmware's time unit (durations, velocities per 10 ms)
VELOCITY_LIMIT = 180  # ticks per 10 ms: the fastest any motor moves
FIRMWARE = (3, 8)  # master firmware version, revision
