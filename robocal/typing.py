"""Array types of the library's annotations, defined once.

Results and stored arrays are float64 (`FloatArray`: mm, rad, px …), index arrays are
`IntArray`, masks `BoolArray` and pose ids `StrArray`. Public functions that convert their
input with `numpy.asarray` (lists, tuples, arrays of any dtype) take `numpy.typing.ArrayLike`.
Shapes are documented in the docstrings, not in the types.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ArrayLike", "BoolArray", "FloatArray", "IntArray", "StrArray"]

FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.intp]
BoolArray: TypeAlias = NDArray[np.bool_]
StrArray: TypeAlias = NDArray[np.str_]
