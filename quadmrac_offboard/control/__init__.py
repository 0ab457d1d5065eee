"""The paper's control maths: design, update laws, per-axis MRAC, altitude PID, step.

Pure computation: nothing in this package does I/O, reads a clock or imports asyncio.
"""
