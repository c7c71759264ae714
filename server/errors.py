"""The one error a request can fail with on purpose, and its HTTP answer."""

from __future__ import annotations

import math
from typing import Any

from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse


class SubmissionError(Exception):
    """A request that cannot be accepted; ``status`` is the HTTP code to answer with."""

    def __init__(
        self,
        status: int,
        message: str,
        loc: list[str | int] | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.loc = loc or []
        self.headers = headers


def submission_error_response(_request: object, exc: Exception) -> JSONResponse:
    """The HTTP answer to a :class:`SubmissionError`, in FastAPI's error shape for 422."""
    assert isinstance(exc, SubmissionError)
    detail: object = exc.message
    if exc.status == 422:
        detail = [{"loc": exc.loc, "msg": exc.message, "type": "value_error"}]
    return JSONResponse(status_code=exc.status, content={"detail": detail}, headers=exc.headers)


def validation_error_response(_request: object, exc: Exception) -> JSONResponse:
    """FastAPI's 422, with non-finite inputs echoed as text: JSON has no NaN or Infinity.

    The default handler echoes each bad input as given, and fails with a 500 on a NaN.
    """
    assert isinstance(exc, RequestValidationError)
    return JSONResponse(status_code=422, content={"detail": _json_safe(exc.errors())})


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if value is None or isinstance(value, str | int | float | bool):
        return value
    return str(value)
