"""The bottom layer: what every other package may import, and which imports none of them.

- :mod:`core.config`: the typed configuration (the paper's Table 1 and PAPER.md's choices), from TOML;
- :mod:`core.observation`: a drone's observation (the wire's integer form) and its feature vectors;
- :mod:`core.actions`: moves, modes and the action arrays a policy returns;
- :mod:`core.counter_rng`: the counter-based random numbers that make the distributed run equal the
  in-process one.
- :mod:`core.pheromone` (and its compiled kernel) and :mod:`core.windows`: Eq. 4 and the windows around drones,
  the arithmetic both the world's fields and each drone's own map (comms.maps) run.

The layers above (pyproject.toml's import-linter contracts, checked by ``make test``): ``protocol`` (the
wire: plain arrays and these types), ``comms`` (the link and the maps it feeds), ``world`` (the simulation),
``agent`` (policies), ``trainer`` (the learner), ``nodes`` (the processes); ``emberswarm`` is the face (CLI,
experiments, adapters).
"""
