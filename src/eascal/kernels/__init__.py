"""numba kernels of eascal.

Each kernel works on plain int/float64 arrays in the units of docs/conventions.md §1
and imports nothing from the rest of the package. They compile lazily on first
call (``cache=True`` keeps the machine code on disk); the public functions that
wrap them validate, convert and document.
"""
