"""``python -m rheodem.cli ...``: the same as the ``rheodem`` command."""

import sys

from rheodem.cli import main

sys.exit(main())
