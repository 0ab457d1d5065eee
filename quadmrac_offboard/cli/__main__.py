"""``python -m quadmrac_offboard.cli``: the same as the ``quadmrac`` command."""

from quadmrac_offboard.cli import main

raise SystemExit(main())
