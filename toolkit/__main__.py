"""``python -m toolkit`` is the ``occ`` command."""

import sys

from .cli import main

sys.exit(main())
