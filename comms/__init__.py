"""The link and what it does to the pheromone maps: below world and agent, above the wire.

- :mod:`comms.link`: the seeded link model (loss, latency, bandwidth, range, smoke; frames sized from the
  wire's MAVLink layouts);
- :mod:`comms.reports`: a tick's map reports (who deposited where);
- :mod:`comms.gossip`: the gossip model (broadcasts, hops, the reports each drone learns);
- :mod:`comms.maps`: whose map a drone reads (shared / local / gossip; the drones' own maps, Eq. 4 on them)
  and the in-process link of a world (``MapLink``);
- :mod:`comms.peer`: the gossip of one drone process's drones (``GossipPeer``), what the agent node carries
  over the wire.

Pure and deterministic (counter-based draws); no I/O.  In-process and distributed runs use the same code.
"""
