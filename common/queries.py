"""Answering Zenoh queries with JSON: the one way every queryable of the project replies
(driver nodes, the daemon, the simulated world). Text UTF-8 JSON, encoding
application/json."""

from __future__ import annotations

import json
import logging
from typing import Any

import zenoh

log = logging.getLogger(__name__)
JSON = zenoh.Encoding.APPLICATION_JSON


def reply_json(query: zenoh.Query, body: dict[str, Any], ok: bool) -> bool:
    """Answer `query` with `body` as JSON (reply when `ok`, else reply_err) and finalise
    it; False (logged) when the reply could not be sent (the querier is gone)."""
    text = json.dumps(body)
    try:
        if ok:
            query.reply(query.key_expr, text, encoding=JSON)
        else:
            query.reply_err(text, encoding=JSON)
        query.drop()
        return True
    except zenoh.ZError as e:
        log.warning("reply failed: %s", e)
        return False


def query_payload(query: zenoh.Query) -> bytes:
    """The raw payload of `query` (empty when it has none)."""
    return query.payload.to_bytes() if query.payload is not None else b""
