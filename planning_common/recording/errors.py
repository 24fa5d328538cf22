"""The one exception type of the recording package."""

from __future__ import annotations


class BagError(Exception):
    """A bag cannot be written, read or replayed; the message names the file and the problem."""


class UnknownMessageType(BagError):
    """A message type whose definition or Python class is not installed in this environment."""

    def __init__(self, msg_type: str, detail: str):
        super().__init__(f"message type {msg_type} is not available in this environment: {detail}")
        self.msg_type = msg_type
