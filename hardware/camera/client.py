"""Ask the wrist camera (real node or simulated world) for one image, without blocking.

    cam = CameraClient(session, "r1")
    pending = cam.capture_async(timeout=5.0)
    ... pending.done() ... frame = pending.result()   # Frame | raises CaptureError
"""

from __future__ import annotations

import json
import threading
import uuid
from dataclasses import dataclass

import cv2
import numpy as np
import zenoh

from .keys import CameraKeys, Intrinsics


class CaptureError(RuntimeError):
    """No image: the camera did not answer, answered an error, or sent something unreadable."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One image (H×W×3 uint8, BGR as OpenCV), its intrinsics and stamp (unix s)."""

    image: np.ndarray
    intrinsics: Intrinsics
    stamp: float


def decode_reply(payload: bytes, attachment: bytes | None) -> Frame:
    """A capture reply's PNG payload and JSON attachment → Frame (CaptureError if bad)."""
    if attachment is None:
        raise CaptureError("capture reply has no attachment with the intrinsics")
    try:
        meta = json.loads(attachment)
        intr = Intrinsics(int(meta["width"]), int(meta["height"]), float(meta["fx"]),
                          float(meta["fy"]), float(meta["cx"]), float(meta["cy"]))
        stamp = float(meta["stamp"])
    except (ValueError, KeyError, TypeError) as exc:
        raise CaptureError(f"capture attachment unreadable: {exc}") from None
    image = cv2.imdecode(np.frombuffer(payload, np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise CaptureError("capture payload is not a PNG image")
    if image.shape[:2] != (intr.height, intr.width):
        raise CaptureError(f"image is {image.shape[1]}×{image.shape[0]}, attachment says "
                           f"{intr.width}×{intr.height}")
    return Frame(image, intr, stamp)


class PendingCapture:
    """A capture asked for and not yet answered."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self._frame: Frame | None = None
        self._error: str | None = None

    def _set(self, frame: Frame | None, error: str | None) -> None:
        if not self._event.is_set():
            self._frame, self._error = frame, error
            self._event.set()

    def done(self) -> bool:
        return self._event.is_set()

    def result(self, timeout: float | None = 0.0) -> Frame:
        if not self._event.wait(timeout):
            raise CaptureError("no image yet")
        if self._frame is None:
            raise CaptureError(self._error or "no image")
        return self._frame


class CameraClient:
    """Client of one robot's camera keys on an open session."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.session, self.keys = session, CameraKeys(robot)

    def capture_async(self, timeout: float = 5.0) -> PendingCapture:
        pending = PendingCapture()

        def on_reply(reply: zenoh.Reply) -> None:
            if reply.ok is None:
                pending._set(None, "camera: " + reply.err.payload.to_bytes().decode(
                    "utf-8", "replace")[:200])
                return
            att = reply.ok.attachment
            try:
                frame = decode_reply(reply.ok.payload.to_bytes(),
                                     None if att is None else att.to_bytes())
            except CaptureError as exc:
                pending._set(None, str(exc))
                return
            pending._set(frame, None)

        def on_done() -> None:
            pending._set(None, "no answer from the camera")

        self.session.get(self.keys.capture, zenoh.handlers.Callback(on_reply, on_done),
                         payload=json.dumps({"id": uuid.uuid4().hex}), timeout=timeout)
        return pending

    def capture(self, timeout: float = 5.0) -> Frame:
        return self.capture_async(timeout).result(timeout + 1.0)

    def present(self, timeout: float = 1.0) -> bool:
        """Whether something serves the capture key (a liveliness token or a queryable)."""
        replies = self.session.liveliness().get(self.keys.alive, timeout=timeout)
        return any(r.ok is not None for r in replies)
