"""Studies built on the toolkit: the paper reproduced, realism, the demo.

- :mod:`eascal.studies.paper`: every figure and number of the paper.
- :mod:`eascal.studies.realism`: calibrations on realistic showers.
- :mod:`eascal.studies.demo`: the quick-start demonstration.
"""
