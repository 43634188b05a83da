"""``python -m eascal.cli``: the eascal command (:mod:`eascal.cli.entry`)."""

import sys

from eascal.cli.entry import main

sys.exit(main())
