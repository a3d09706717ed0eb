"""ARCOS numbers the emulator answers to (its own copy; docs/base.md describes them)."""

from __future__ import annotations

HEADER = b"\xfa\xfb"
MAX_COUNT = 204  # a larger count byte is dropped as garbage

# packet IDs the robot sends
SYNC0, SYNC1, SYNC2 = 0, 1, 2
SIP_STOPPED, SIP_MOVING = 0x32, 0x33
CONFIG_REPLY = 0x20

# argument type bytes
ARG_POS, ARG_NEG, ARG_STR = 0x3B, 0x1B, 0x2B

# client commands
PULSE = 0
OPEN = 1
CLOSE = 2
ENABLE = 4
SETA = 5
SETV = 6
SETO = 7
MOVE = 8
SETRV = 10
VEL = 11
HEAD = 12
DHEAD = 13
CONFIG = 18
RVEL = 21
SETRA = 23
STOP = 29
VEL2 = 32
HOSTBAUD = 50
ESTOP = 55

THETA_UNITS = 4096  # THPOS units per revolution
WATCHDOG_S = 2.0
SIP_PERIOD_S = 0.1
