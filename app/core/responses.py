"""A JSON response for numpy arrays: orjson writes them directly, ~10x faster than lists
through the standard encoder (the series and spectrograms are 10^4-10^5 numbers)."""

from __future__ import annotations

from typing import Any

import numpy as np
import orjson
from starlette.responses import JSONResponse


class ArrayJSONResponse(JSONResponse):
    def render(self, content: Any) -> bytes:
        return orjson.dumps(
            content, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS, default=_fallback
        )


def _fallback(value: Any) -> Any:
    if isinstance(value, np.ndarray):  # not C-contiguous, or an unusual dtype
        return np.ascontiguousarray(value, dtype=np.float64)
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot serialise {type(value).__name__}")
