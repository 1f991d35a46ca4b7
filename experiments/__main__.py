"""`python -m experiments`: see experiments/cli.py."""

from experiments.cli import main

raise SystemExit(main())
