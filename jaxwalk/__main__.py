"""``python -m jaxwalk``: the command line interface (:mod:`jaxwalk.cli`)."""

from jaxwalk.cli import main

raise SystemExit(main())
