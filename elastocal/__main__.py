"""``python -m elastocal`` is the ``elastocal`` command."""

import sys

from .cli import main

sys.exit(main())
