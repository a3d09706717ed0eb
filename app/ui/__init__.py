"""The tablet's web page, served by the daemon (docs/ui.md).

The page is static (plain ES modules, no build step) and talks to the daemon over one
WebSocket. Behind the WebSocket, :mod:`app.ui.bridge` speaks to the robot only through
the public task interface over Zenoh (docs/app.md): the same keys and the same checks as
any other client, through its own session (so a router's access control applies to it).
The UI has no back door into the drivers.
"""
