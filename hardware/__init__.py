"""Device drivers (Katana arm over KNI serial, mobile base over ARCOS serial), their Zenoh
nodes, and the arm's kinematics (pure functions)."""
