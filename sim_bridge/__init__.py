"""The vehicle side: the paper's quadrotor plant, sensors and (later) the MAVLink vehicle.

Never imports ``quadmrac_offboard.control``: the plant knows nothing of the controller.
"""

import quadmrac_offboard.common.numba_cache  # noqa: F401  (before numba: the kernels' cache)
