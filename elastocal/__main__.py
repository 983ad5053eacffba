"""``python -m elastocal`` is the ``elastocal`` command."""

import sys

from elastocal.cli import main

sys.exit(main())
