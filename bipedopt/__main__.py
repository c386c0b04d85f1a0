"""``python -m bipedopt``: same as the ``bipedopt`` command."""

from bipedopt.cli import main

raise SystemExit(main())
