"""The named failures of the base driver; every one derives from `BaseError`.
`SpeedOutOfRange` is also a `ValueError` (bad input, found before anything is sent)."""

from __future__ import annotations


class BaseError(Exception):
    """Base of every error the base driver raises."""


class NoAnswer(BaseError):
    """The robot did not answer the connection handshake (SYNC0–2, OPEN)."""


class LinkLost(BaseError):
    """The robot went silent (no SIP within the silence timeout) or the port failed; the
    driver is reconnecting."""


class Stalled(BaseError):
    """A wheel reports a stall (the motors push against an obstacle)."""


class BadPortUrl(BaseError, ValueError):
    """The serial URL cannot be opened by any pyserial handler (e.g. ``foo://x``): a usage
    error, not a device error."""


class SpeedOutOfRange(BaseError, ValueError):
    """A commanded speed outside the base model's limits; raised before anything is sent."""
