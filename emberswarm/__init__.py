"""EmberSwarm: distributed simulator and controller for wildfire-fighting drone swarms."""
__version__ = "0.1.0"
