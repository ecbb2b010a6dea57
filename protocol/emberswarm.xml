<?xml version="1.0"?>
<mavlink>
  <!-- EmberSwarm MAVLink 2 dialect: the single source of the wire format (docs/PROTOCOL.md).      -->
  <!-- Private message id range 43000 - 43099.  (42000 - 42099 is taken by pymavlink's icarous.xml; -->
  <!-- common.xml uses ids up to 12920; cubepilot 50001+, csAirLink 52000+, storm32 60000+.)       -->
  <!-- Grid conventions: x grows east, y grows north, cells are integers 0..N-1.                  -->
  <!-- 7x7 window masks are uint64 bit fields: bit (row*7 + col) with row = dy+3 (dy grows north)  -->
  <!-- and col = dx+3; bits 49..63 are always 0.  5x5 patches are flattened the same way, index    -->
  <!-- (dy+2)*5 + (dx+2).  Pheromone amounts are uint16 in steps of 0.001 (RHO_QUANTUM).           -->
  <!-- The Python module is generated from this file by `python -m protocol.dialect`.            -->
  <include>common.xml</include>
  <enums>
    <enum name="EMBER_MODE">
      <description>Flight mode of a simulated drone (core.actions.MODE_*).</description>
      <entry value="0" name="EMBER_MODE_SEARCH"><description>Searching for fire.</description></entry>
      <entry value="1" name="EMBER_MODE_SUPPRESS"><description>Suppressing a detected fire.</description></entry>
      <entry value="2" name="EMBER_MODE_RETURN"><description>Returning to base (battery or payload).</description></entry>
      <entry value="3" name="EMBER_MODE_LOST"><description>Out of battery away from base.</description></entry>
      <entry value="4" name="EMBER_MODE_HOLD"><description>Holding its cell (a ground station's hold): hovers and drops nothing until commanded to search or return, or its battery sends it home.</description></entry>
    </enum>
    <enum name="EMBER_ROLE">
      <description>Role of a process asking to join a mission.</description>
      <entry value="1" name="EMBER_ROLE_DRONE"><description>A drone agent process (gets a drone id 1..250).</description></entry>
      <entry value="2" name="EMBER_ROLE_TRAINER"><description>The trainer.</description></entry>
      <entry value="3" name="EMBER_ROLE_VIEWER"><description>A recorder or viewer (read only).</description></entry>
    </enum>
    <enum name="EMBER_JOIN_STATUS">
      <description>Answer of the world to a join request.</description>
      <entry value="0" name="EMBER_JOIN_STATUS_OK"><description>Accepted; drone_id is assigned.</description></entry>
      <entry value="1" name="EMBER_JOIN_STATUS_FULL"><description>No free drone id left.</description></entry>
      <entry value="2" name="EMBER_JOIN_STATUS_BAD_VERSION"><description>Protocol version mismatch.</description></entry>
      <entry value="3" name="EMBER_JOIN_STATUS_ID_TAKEN"><description>The requested drone id is in use.</description></entry>
      <entry value="4" name="EMBER_JOIN_STATUS_BAD_ROLE"><description>The role is not accepted by this world.</description></entry>
    </enum>
    <enum name="EMBER_TICK_FLAGS" bitmask="true">
      <description>Flags of EMBER_TICK.</description>
      <entry value="1" name="EMBER_TICK_FLAGS_EPISODE_END"><description>This is the last tick of the episode.</description></entry>
      <entry value="2" name="EMBER_TICK_FLAGS_RESET"><description>The world was reset; this tick starts a new episode.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="43000" name="EMBER_OBSERVATION">
      <description>World to drone (source system = drone id, component 1): the local observation of one drone at one tick, field for field core.observation.Observations.  151 bytes of payload.</description>
      <field type="uint32_t" name="tick">Simulation tick (count, 0-based) this observation belongs to.</field>
      <field type="uint16_t" name="x">Drone cell x (0..grid-1, east).</field>
      <field type="uint16_t" name="y">Drone cell y (0..grid-1, north).</field>
      <field type="uint16_t" name="grid">Grid side N in cells (8..4096).</field>
      <field type="uint16_t[25]" name="rho_fire">5x5 fire pheromone patch, index (dy+2)*5+(dx+2), steps of 0.001 (uint16, cap 65.535).</field>
      <field type="uint16_t[25]" name="rho_cov">5x5 coverage pheromone patch, same layout and quantum as rho_fire.</field>
      <field type="uint64_t" name="seen">7x7 mask of cells already seen by the swarm; bit row*7+col, row = dy+3, col = dx+3.  Cells outside the grid read 1.</field>
      <field type="uint64_t" name="burning">7x7 mask of burning cells, same layout.  Cells outside the grid read 0.</field>
      <field type="uint64_t" name="drones">7x7 mask of other drones, same layout; the centre bit (24) is always 0.</field>
      <field type="uint8_t" name="payload">Extinguishing balls left (count).</field>
      <field type="uint16_t" name="energy">Battery fraction in steps of 0.0001 (0..10000 = 0..100 %).</field>
      <field type="uint8_t" name="cooldown">Ticks until the next drop is allowed (count).</field>
      <field type="uint8_t" name="mode" enum="EMBER_MODE">Flight mode decided by the world.</field>
      <field type="float" name="reward">Reward of the previous tick (IEEE float32, dimensionless).</field>
      <field type="uint8_t[8]" name="n_new">N_new of Eq. 2 for the 8 candidate moves (index = move id): never-seen cells in the window of radius heuristic.count_radius centred on each candidate cell (count, at most 225); cells outside the grid count as seen.</field>
    </message>
    <message id="43001" name="EMBER_ACTION">
      <description>Drone to world (source system = drone id, component 191): the action chosen for one tick.  10 bytes of payload.</description>
      <field type="uint32_t" name="tick">Tick of the observation this action answers.</field>
      <field type="uint8_t" name="move">Move id 0..8: k in 0..7 points 45*k degrees counter-clockwise from east; 8 = stay.</field>
      <field type="uint8_t" name="drop">1 = drop one ball on the current cell this tick, 0 = no drop.</field>
      <field type="uint32_t" name="policy_version">Version of the policy weights that chose the action (0 = heuristic / none).</field>
    </message>
    <!-- id 43002 was EMBER_DEPOSIT: never sent (the world derives every deposit from the drones' map reports); retired, not reused -->
    <message id="43003" name="EMBER_FIRE_DETECTION">
      <description>A drone detected burning cells: the 7x7 burning mask around its cell.  The world sends it on world/events, on behalf of the drone, in the tick a drone starts to see fire (at least one bit set, none the tick before).  Its size is also that of one map report on the modelled up link.</description>
      <field type="uint32_t" name="tick">Tick of the detection.</field>
      <field type="uint16_t" name="x">Drone cell x (0..grid-1).</field>
      <field type="uint16_t" name="y">Drone cell y (0..grid-1).</field>
      <field type="uint64_t" name="burning">7x7 mask of burning cells; bit row*7+col, row = dy+3, col = dx+3.</field>
      <field type="uint8_t" name="radius">Detection radius in cells (1..3); bits outside the radius are 0.</field>
    </message>
    <message id="43004" name="EMBER_PAYLOAD_DROP">
      <description>World event: a drone dropped one extinguishing ball.  Sent by the world on world/events, on behalf of the drone (source system = drone id), for every drop.</description>
      <field type="uint32_t" name="tick">Tick of the drop.</field>
      <field type="uint16_t" name="x">Cell x where the ball landed (the drone cell).</field>
      <field type="uint16_t" name="y">Cell y where the ball landed.</field>
      <field type="uint8_t" name="radius">Suppression radius in cells (0..3, square window).</field>
      <field type="uint8_t" name="payload_left">Balls left after the drop (count).</field>
      <field type="uint16_t" name="extinguished">Burning cells put out by this drop (count).</field>
    </message>
    <message id="43005" name="EMBER_JOIN_REQUEST">
      <description>A process asks the world to join the mission (sent from system 254 = unassigned, via the join queryable).</description>
      <field type="uint64_t" name="nonce">Random number chosen by the requester; echoed in the reply.</field>
      <field type="uint16_t" name="protocol_version">EmberSwarm protocol version of the requester (protocol.constants.PROTOCOL_VERSION).</field>
      <field type="uint8_t" name="requested_id">Drone id wanted (1..250), or 0 for any free id.</field>
      <field type="uint8_t" name="role" enum="EMBER_ROLE">Role of the requester.</field>
      <field type="char[16]" name="name">Printable ASCII label of the requester (host/process), NUL padded.</field>
    </message>
    <message id="43006" name="EMBER_JOIN_REPLY">
      <description>World (system 251) answers a join request.</description>
      <field type="uint64_t" name="nonce">The nonce of the request.</field>
      <field type="uint32_t" name="tick">Current world tick.</field>
      <field type="uint16_t" name="grid">Grid side N in cells.</field>
      <field type="uint16_t" name="protocol_version">Protocol version of the world.</field>
      <field type="uint8_t" name="drone_id">Assigned drone id (1..250) = MAVLink system id to use; 0 unless status is OK and role is drone.</field>
      <field type="uint8_t" name="status" enum="EMBER_JOIN_STATUS">Outcome.</field>
      <field type="uint8_t" name="drones">Number of drones in the mission (count).</field>
    </message>
    <message id="43007" name="EMBER_TICK">
      <description>World (system 251) announces a tick on ember/MISSION/world/tick (lockstep clock).</description>
      <field type="uint32_t" name="tick">Tick number.</field>
      <field type="uint32_t" name="episode">Episode number (0-based).</field>
      <field type="uint32_t" name="time_ms" units="ms">Wall-clock milliseconds since the world started (wraps after 49 days).</field>
      <field type="uint8_t" name="drones">Number of drones in the mission (count).</field>
      <field type="uint8_t" name="flags" enum="EMBER_TICK_FLAGS" display="bitmask">EMBER_TICK_FLAGS bits.</field>
    </message>
    <message id="43008" name="EMBER_MAP_GOSSIP">
      <description>Drone-to-drone gossip (link.mode = gossip): one drone's map report of one tick (its cell and the burning cells it detected, i.e. its pheromone deposits), broadcast to the drones in range and passed on by them up to link.gossip_hops times.</description>
      <field type="uint32_t" name="tick">Tick the origin drone made the report.</field>
      <field type="uint8_t" name="origin">Drone id (1..250) that made the report; the frame's system id is the drone that sent it.</field>
      <field type="uint8_t" name="hops">Drones the report passed through before this frame (0 = the origin sends it).</field>
      <field type="uint16_t" name="x">Origin drone cell x (0..grid-1).</field>
      <field type="uint16_t" name="y">Origin drone cell y (0..grid-1).</field>
      <field type="uint64_t" name="burning">7x7 mask of the burning cells it detected; bit row*7+col, row = dy+3, col = dx+3.</field>
    </message>
  </messages>
</mavlink>
