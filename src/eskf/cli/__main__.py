"""``python -m eskf.cli``: the ``eskf`` command."""

import sys

from eskf.cli import main

sys.exit(main())
