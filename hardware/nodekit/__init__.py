"""Conventions shared by every Zenoh node of the robot and by the onboard daemon
(docs/API.md, "Node conventions"):

- `payload`: strict JSON requests (size and nesting bounds, numbers only where numbers
  are expected, bounded ids) raising one `BadRequest(field, message)`;
- `zenoh_config`: a loopback-only session by default, explicit endpoints, or Zenoh's own
  JSON5 configuration file (TLS, user/password, access control); the argparse options;
- `commands`: a bounded worker pool (overflow is answered `busy`), idempotency by request
  id over a bounded history, and the JSON reply helpers;
- `watchdog`: per-client heartbeats and a watchdog bound to the client that issued the
  active command;
- `keys`: the one robot-name rule and the keys every node has (`NodeKeys`);
- `server`: the request path of a command node (`CommandServer`: lanes, ledger, the
  motion bound to its commander, replies and their events);
- `client`: the client side (`NodeClient`: commands, heartbeat thread, liveliness);
- `cli`: the node command line and the life of a node process (`run_node`).
"""
