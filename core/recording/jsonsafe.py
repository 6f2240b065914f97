"""JSON sanitising for recorded payloads: whatever a session hands over, ``json.dumps`` accepts."""

from __future__ import annotations

import dataclasses
import math
from enum import Enum
from typing import Any, Protocol, runtime_checkable

import numpy as np

# Tuples, not ``X | Y`` unions: a union written in the function is built again on every call.
_PLAIN = (str, int, bool)
_SEQUENCES = (list, tuple, set, frozenset)


@runtime_checkable
class SupportsToDict(Protocol):
    """A record that says how it is written as JSON (``Decision``, ``Snapshot``, ``Transition``)."""

    def to_dict(self) -> dict[str, Any]: ...


def json_safe(value: Any) -> Any:
    """A copy of ``value`` made of plain JSON values, that ``json.dumps(allow_nan=False)`` accepts.

    Enums become their value; records with ``to_dict()`` that dict; other dataclasses their
    ``asdict``; mappings get string keys; sequences and sets become lists; non-finite floats
    become None; numpy arrays and scalars become Python ones; anything else unknown becomes its
    ``str``, because a diagnostic payload must never stop a session.
    """
    kind = type(value)
    # Plain leaves by their exact type, first: most of a payload is these.
    if value is None or kind is str or kind is int or kind is bool:
        return value
    if kind is float:
        return value if math.isfinite(value) else None
    # Enums before their bases: a StrEnum or IntEnum would pass as the str or int it also is.
    if isinstance(value, Enum):
        return json_safe(value.value)
    if isinstance(value, _PLAIN):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, _SEQUENCES):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if isinstance(value, SupportsToDict):
        return json_safe(value.to_dict())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return json_safe(dataclasses.asdict(value))
    return str(value)


__all__ = ["SupportsToDict", "json_safe"]
