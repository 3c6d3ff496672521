"""``python -m hybridform`` — the same as the ``hybridform`` console script."""

from .cli import main

raise SystemExit(main())
