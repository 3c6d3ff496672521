"""``python -m hybridform`` — the same as the ``hybridform`` console script."""

from hybridform.cli import main

raise SystemExit(main())
