"""How the compiled (numba) kernels take their tables: named in the source, plain tuples at the call.

Every kernel's table is a ``typing.NamedTuple`` (fields named and documented where they are
defined). numba types a plain tuple in its C dispatcher, in well under a microsecond, but a
NamedTuple field by field in Python: 3-6 us per call for this project's tables (measured), more
than some kernels take. So Python calls a kernel with :func:`kernel_args` of the table, and the
kernel names it again as its first statement (``table = ExpertObservationTable(*table)``), which
costs nothing in compiled code.
"""

from __future__ import annotations

from typing import Any


def kernel_args(table: tuple[Any, ...]) -> tuple[Any, ...]:
    """``table`` (a NamedTuple, possibly holding others) as nested plain tuples, the form compiled kernels are
    called with."""
    return tuple(kernel_args(value) if isinstance(value, tuple) else value for value in table)
