"""`python -m rhhi` is the `rhhi` console script."""

from rhhi.cli import main

raise SystemExit(main())
