"""MAVLink without I/O (framing, decoding, signing, tlog) and a thin asyncio UDP adapter."""
