"""Secrets out of every log line: join, invite and owner tokens, keys. ``install()`` (called
by ``commands.uvicorn_config``, so by ``mien serve`` and every embedded server) wraps the
logging record factory, so each record from any logger (uvicorn's access log
``"GET /ws?token=..."``, mien's own, a library's) has its message, its string arguments
and its traceback text redacted before any handler or formatter sees it. A factory rather
than a filter: a filter on a logger misses records propagated from its children, and a
handler added later (a test's capture, an operator's file handler) would have none.

What is redacted (case-insensitive): the value of any query or form parameter whose name
contains ``token``, ``secret``, ``password`` or ``invite``, or is ``key``, ``sig`` or
``signature`` or ends in ``_key``/``-key`` (``room_key``, ``api-key``; not ``monkey``); the
websocket subprotocol ``mien.token.<token>``; ``Bearer <token>``; and anything shaped like a
JWT (``eyJ...``.``...``.``...``). The value becomes ``[redacted]``; the rest of the line
(the path, the status) stays as it was."""

from __future__ import annotations

import logging
import re
import threading
from collections.abc import Callable
from typing import Any

REDACTED = "[redacted]"

_PARAM = re.compile(
    r"(?P<name>(?<![A-Za-z0-9_.-])(?:[A-Za-z0-9_.-]*(?:token|secret|passw(?:or)?d|invite)"
    r"[A-Za-z0-9_.-]*|(?:[A-Za-z0-9_.-]*[_.-])?(?:key|apikey|sig|signature))=)"
    r"(?P<value>[^&\s\"'#;,]+)",
    re.IGNORECASE,
)
_SUBPROTOCOL = re.compile(r"(mien\.token\.)[^\s,\"';]+", re.IGNORECASE)
_BEARER = re.compile(r"(\bBearer\s+)[^\s,\"';]+", re.IGNORECASE)
_JWT = re.compile(r"\beyJ[A-Za-z0-9_-]{4,}\.[A-Za-z0-9_-]{4,}\.[A-Za-z0-9_-]+")


def redact(text: str) -> str:
    """``text`` with every token value replaced by ``[redacted]``."""
    if "=" in text:
        text = _PARAM.sub(lambda m: m.group("name") + REDACTED, text)
    if "mien.token." in text.lower():
        text = _SUBPROTOCOL.sub(r"\1" + REDACTED, text)
    if "earer" in text:
        text = _BEARER.sub(r"\1" + REDACTED, text)
    if "eyJ" in text:
        text = _JWT.sub(REDACTED, text)
    return text


def _redact_arg(arg: Any) -> Any:
    if isinstance(arg, str):
        return redact(arg)
    if arg is None or isinstance(arg, int | float | bool):
        return arg  # keeps %d and %.1f working
    text = str(arg)
    cleaned = redact(text)
    return arg if cleaned == text else cleaned


def redact_record(record: logging.LogRecord) -> None:
    """Redact ``record`` in place: its message, arguments and traceback text."""
    if isinstance(record.msg, str):
        record.msg = redact(record.msg)
    args = record.args
    if isinstance(args, tuple):
        record.args = tuple(_redact_arg(a) for a in args)
    elif isinstance(args, dict):
        record.args = {k: _redact_arg(v) for k, v in args.items()}
    if record.exc_info and not record.exc_text:
        # formatted once here (the formatters reuse exc_text), so a token in an
        # exception's message or a traceback's locals line is redacted too
        record.exc_text = redact(logging.Formatter().formatException(record.exc_info))
    elif record.exc_text:
        record.exc_text = redact(record.exc_text)
    if record.stack_info:
        record.stack_info = redact(record.stack_info)


_lock = threading.Lock()
_installed: Callable[..., logging.LogRecord] | None = None


def install() -> None:
    """Redact every log record of this process from now on (idempotent)."""
    global _installed
    with _lock:
        current = logging.getLogRecordFactory()
        if current is _installed:
            return
        inner = current

        def factory(*args: Any, **kwargs: Any) -> logging.LogRecord:
            record = inner(*args, **kwargs)
            redact_record(record)
            return record

        logging.setLogRecordFactory(factory)
        _installed = factory


def installed() -> bool:
    return _installed is not None and logging.getLogRecordFactory() is _installed
