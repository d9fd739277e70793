"""``python -m skelfuse.cli``: the same as the ``skelfuse`` command."""

import sys

from . import main

sys.exit(main())
