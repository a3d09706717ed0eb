"""The onboard daemon: Zenoh wiring between the behaviour tree, the hardware nodes and the
tablet UI's commands. Not yet written."""
