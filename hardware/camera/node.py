"""The real wrist camera on Zenoh: frames from OpenCV VideoCapture (a V4L2 device index
or path, or any source VideoCapture opens, e.g. a video file), served as PNG on the
capture queryable with the intrinsics in the attachment (docs/app.md "Wrist camera").

    python -m hardware.camera --source 0 --robot NAME --intrinsics CAMERA.json
        [--listen EP]... [--connect EP]... [--flush N]

CAMERA.json: {"width", "height", "fx", "fy", "cx", "cy"} (OpenCV pinhole). A frame whose
size differs from it is refused (the calibration would not hold). One capture at a time;
the device is read in a worker thread, never in Zenoh's callback.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np
import zenoh

from .keys import CameraKeys, Intrinsics, intrinsics_dict

log = logging.getLogger("hardware.camera.node")
PNG = zenoh.Encoding.IMAGE_PNG


class CameraError(RuntimeError):
    """The device cannot give a frame (named)."""


def load_intrinsics(path: str) -> Intrinsics:
    """CAMERA.json → Intrinsics; ValueError naming the field if bad."""
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"camera file {path}: {exc}") from None
    if not isinstance(d, dict):
        raise ValueError(f"camera file {path}: must hold a JSON object")
    vals = {}
    for key in ("width", "height", "fx", "fy", "cx", "cy"):
        v = d.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v <= 0:
            raise ValueError(f"camera file {path}: field {key!r} must be a positive number")
        vals[key] = v
    try:
        return Intrinsics(int(vals["width"]), int(vals["height"]), float(vals["fx"]),
                          float(vals["fy"]), float(vals["cx"]), float(vals["cy"]))
    except ValueError as exc:
        raise ValueError(f"camera file {path}: {exc}") from None


class VideoSource:
    """One VideoCapture; `read()` returns the next BGR frame (a file rewinds at its end)."""

    def __init__(self, source: str, flush: int = 0,
                 opener: Callable[[Any], cv2.VideoCapture] = cv2.VideoCapture) -> None:
        self.source = int(source) if source.isdigit() else source
        self.flush = flush
        self._cap = opener(self.source)
        if not self._cap.isOpened():
            raise CameraError(f"cannot open camera source {source!r}")
        self._lock = threading.Lock()

    def read(self) -> np.ndarray:
        with self._lock:
            for _ in range(self.flush):  # drop frames the driver buffered before the request
                self._cap.grab()
            ok, frame = self._cap.read()
            if not ok and isinstance(self.source, str):
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok, frame = self._cap.read()
            if not ok or frame is None:
                raise CameraError("the camera gave no frame (device lost?)")
            if frame.ndim == 2:
                frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
            return frame

    def close(self) -> None:
        self._cap.release()


class CameraNode:
    """Serves a VideoSource on the capture key of robot `robot`."""

    def __init__(self, source: VideoSource, intrinsics: Intrinsics, session: zenoh.Session,
                 robot: str) -> None:
        self.source, self.intrinsics, self.session = source, intrinsics, session
        self.keys = CameraKeys(robot)
        self._busy = threading.Lock()
        self._queryable: Any = None
        self._token: Any = None

    def start(self) -> None:
        self._queryable = self.session.declare_queryable(self.keys.capture, self._on_query)
        self._token = self.session.liveliness().declare_token(self.keys.alive)
        log.info("camera node serving %s", self.keys.capture)

    def close(self) -> None:
        for ent in (self._token, self._queryable):
            if ent is not None:
                try:
                    ent.undeclare()
                except zenoh.ZError:
                    pass
        self._token = self._queryable = None

    def _on_query(self, query: zenoh.Query) -> None:
        if not self._busy.acquire(blocking=False):
            query.reply_err(json.dumps({"error": "busy", "message": "a capture is running"}))
            return
        threading.Thread(target=self._serve, args=(query,), daemon=True,
                         name="camera-capture").start()

    def _serve(self, query: zenoh.Query) -> None:
        try:
            frame = self.source.read()
            h, w = frame.shape[:2]
            if (w, h) != (self.intrinsics.width, self.intrinsics.height):
                raise CameraError(f"frame is {w}×{h} but the calibration is for "
                                  f"{self.intrinsics.width}×{self.intrinsics.height}")
            ok, png = cv2.imencode(".png", frame)
            if not ok:
                raise CameraError("PNG encoding failed")
            meta = {"stamp": time.time(), **intrinsics_dict(self.intrinsics)}
            query.reply(self.keys.capture, png.tobytes(), encoding=PNG,
                        attachment=json.dumps(meta))
        except CameraError as exc:
            log.warning("capture failed: %s", exc)
            query.reply_err(json.dumps({"error": "camera_error", "message": str(exc)}))
        finally:
            query.drop()
            self._busy.release()
