"""``python -m hybridform`` — the same as the ``hybridform`` console script."""

from hybridform.cli._program import main

raise SystemExit(main())
