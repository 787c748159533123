"""Compiled kernels: numba ``@njit`` functions on arrays and scalars only.

Nothing here validates its input or imports the rest of the package; the
public modules check arguments once and call these.
"""
