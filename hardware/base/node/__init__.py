"""The base on Zenoh (docs/base.md, "Zenoh node"): odometry at 10 Hz with covariance,
state, cmd_vel with its 0.6 s timeout, stop / estop / motors / goto as queryables, a
liveliness token, the goto's heartbeat watchdog.

    python -m hardware.base.node --port URL --robot NAME [--listen EP] [--connect EP]
        [--zenoh-config FILE.json5] [--odom-rate HZ] [--heartbeat-timeout S]

Modules: `requests` (validation), `execution` (commands → outcomes, the goto loop),
`watchdog` (the cmd_vel timeout), `server` (`BaseNode`: the Zenoh wiring on nodekit's
`CommandServer`, which holds the goto's heartbeat watchdog), `__main__` (the command
line).
"""

from .server import BaseNode, NodeConfig

__all__ = ["BaseNode", "NodeConfig"]
