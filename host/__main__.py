"""``python -m host``: the same as ``nf-host``."""

from .cli import main

raise SystemExit(main())
