"""Physical constants, written once for the kernels and the package.

The kernels import nothing from the rest of eascal, so the package takes its
constants from here (:data:`eascal.frame.C_M_PER_NS` is this one).

>>> C_M_PER_NS
0.299792458
"""

#: Speed of light in vacuum, metres per nanosecond (exact: the metre's definition).
C_M_PER_NS = 0.299792458
