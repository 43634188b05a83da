"""Studies built on the toolkit: the paper reproduced, realism, the demo.

- :mod:`eascal.studies.paper`: every figure and number of the paper.
- :mod:`eascal.studies.realism`: calibrations on realistic showers.
- :mod:`eascal.studies.demo`: the quick-start demonstration.
- :mod:`eascal.studies.plan_simulation`: the terms of the statistical floor
  measured on a quick simulation, for ``eascal plan``.
"""
