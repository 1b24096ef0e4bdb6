"""Read-only arrays for frozen result and input objects: a routine that receives one cannot
change its caller's state."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import numpy.typing as npt


def readonly(a: npt.ArrayLike, dtype: Any = np.float64) -> npt.NDArray[Any]:
    """A read-only copy of ``a`` with ``dtype``."""
    arr: npt.NDArray[Any] = np.array(a, dtype=dtype, copy=True)
    arr.flags.writeable = False
    return arr


def freeze_fields(obj: object, names: Iterable[str], dtype: Any = np.float64) -> None:
    """Replace the named fields of a frozen dataclass by read-only copies (in __post_init__)."""
    for name in names:
        object.__setattr__(obj, name, readonly(getattr(obj, name), dtype))
