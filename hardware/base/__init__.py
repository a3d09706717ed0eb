"""The Pioneer base (ARCOS over serial): codec, transport, driver, Zenoh node, client,
and the pure pose EKF (`hardware.base.ekf`). See docs/base.md."""
