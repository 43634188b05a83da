"""``python -m eascal.cli``: the eascal command."""

import sys

from eascal.cli import main

sys.exit(main())
