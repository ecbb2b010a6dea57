"""`emberswarm mavlink`: a mission's drones as MAVLink vehicles for ground stations (``bridge``), and what that
costs (``emberswarm.bench.mavlink``); docs/MAVLINK.md.

The bridge's defaults are declared here, with no imports, so that the CLI can name them in its flags without
loading numpy or zenoh (the agent command pins BLAS threads before numpy loads).
"""

DEFAULT_OUT = "udpout:127.0.0.1:14550"  # where a ground station listens by default (QGroundControl's port)
DEFAULT_RATE_HZ = 2.0  # telemetry intervals per second
