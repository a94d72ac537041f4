"""``python -m allocator.cli``: the command line, as the ``allocator`` script runs it."""

from .main import main

raise SystemExit(main())
