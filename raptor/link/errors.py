"""The link's typed errors, all :class:`raptor.errors.RaptorError` (one printable line each)."""

from __future__ import annotations

from raptor.errors import RaptorError


class LinkError(RaptorError):
    """Base of the link's errors."""


class LinkUnreachable(LinkError):
    """The session could not be opened, or the other side did not answer within the timeout."""


class RemoteError(LinkError):
    """The other side sent an error reply (``code`` for programs, ``reason`` for people)."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(f"{code}: {reason}")
        self.code = code
        self.reason = reason


class CodecError(LinkError):
    """A payload that is not what its key expects; always answered as ``bad-request``."""

    code = "bad-request"

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}" if field else message)
        self.field = field
        self.reason = str(self)


class MalformedJson(CodecError):
    """Not UTF-8 JSON, or not a JSON object."""


class SchemaMismatch(CodecError):
    """Missing or different ``schema`` version."""


class UnknownField(CodecError):
    """A field the message does not define (strict: typos are refused, not ignored)."""


class MissingField(CodecError):
    """A required field is absent."""


class WrongType(CodecError):
    """A field has the wrong JSON type, or a number is not finite."""
