"""Array conventions shared by every module.

The float array type and read-only copies for the frozen result objects.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
#: Boolean masks (e.g. which copies of a batch are still running).
Mask = NDArray[np.bool_]


def frozen(a: ArrayLike) -> Array:
    """A read-only float copy of ``a``, for fields of frozen dataclasses.

    Parameters
    ----------
    a : array_like
        Anything :func:`numpy.array` accepts.

    Returns
    -------
    ndarray of float64
        A new array with ``flags.writeable`` off.
    """
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out
