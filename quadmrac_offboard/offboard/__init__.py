"""The online controller: session logic (no I/O), setpoint encoding and the asyncio app."""
