"""The arm on Zenoh: a driver process that publishes the arm's state, serves commands as
queryables, declares a liveliness token, stops the arm when the commander's heartbeats
stop, and survives losing its device (docs/API.md, "Zenoh interface").

    python -m hardware.katana.node --port URL --robot NAME [--listen EP] [--connect EP]
        [--zenoh-config FILE.json5] [--rate HZ] [--heartbeat-timeout S]

Modules: `requests` (payload validation), `execution` (commands → outcomes), `device`
(state loop, lost device, reopening with backoff), `server` (`ArmNode`: the Zenoh wiring
on nodekit's `CommandServer`, which also holds the watchdog bound to the commander's
heartbeats), `__main__` (the command line).
"""

from .server import ArmNode, NodeConfig

__all__ = ["ArmNode", "NodeConfig"]
