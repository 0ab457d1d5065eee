"""Reading flight logs (tlog; PX4 ULog and ArduPilot DataFlash) for replay."""
