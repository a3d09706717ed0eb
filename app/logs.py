"""Structured logs: one JSON object per line (stamp, level, logger, message, and the
task id when the record carries one: `log.info("...", extra={"task": tid})`)."""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path


class JsonLines(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        out = {"stamp": round(record.created, 3), "level": record.levelname.lower(),
               "logger": record.name, "message": record.getMessage()}
        for key in ("task", "stage", "state", "error", "request"):
            value = getattr(record, key, None)
            if value is not None:
                out[key] = value
        if record.exc_info:
            out["exception"] = self.formatException(record.exc_info).splitlines()[-1]
        return json.dumps(out, ensure_ascii=False)


def setup(log_file: Path | None = None, level: int = logging.INFO) -> None:
    """JSON lines on stderr, and appended to `log_file` if given."""
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file is not None:
        log_file.parent.mkdir(parents=True, exist_ok=True)
        handlers.append(logging.FileHandler(log_file, encoding="utf-8"))
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in handlers:
        h.setFormatter(JsonLines())
        root.addHandler(h)
    root.setLevel(level)
    logging.Formatter.converter = time.gmtime
