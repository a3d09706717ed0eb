"""The wrist camera on Zenoh: `node` serves a real camera (OpenCV VideoCapture) on the
camera keys, `client` asks for images. Keys and payloads: docs/app.md "Wrist camera"."""
