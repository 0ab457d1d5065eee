"""Fault injection: link faults (a seeded, per-direction datagram pipeline, used by the UDP
proxy, in-process by the controller, and on a virtual clock by the fault report), and the
profile files that configure link, sensor and plant faults (configs/faults/*.toml)."""
