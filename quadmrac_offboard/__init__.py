"""quadmrac: decentralized robust MRAC (e-modification) for quadrotors over MAVLink."""

__version__ = "0.1.0"
