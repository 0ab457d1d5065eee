"""Acceptance clients: official MAVSDK examples ported to the ``mavsdk`` 4.x binding, pymavlink
recipes and a MAVProxy session, each a standalone program
(``python -m tests.clients.NAME --url udpin://127.0.0.1:PORT --timeout S``) that exits 0 when
it completes and otherwise prints one line naming the step where it stopped.
``python -m tests.clients.run_all`` runs each against its own ``quadmrac sim``."""
