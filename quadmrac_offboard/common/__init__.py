"""What the controller and the vehicle share: configuration, errors, kinematics, the
compile options of the hot kernels, and MAVLink on the wire (codec, parameter protocol,
tlog writer, transports). ``sim_bridge`` imports nothing else of ``quadmrac_offboard``."""
