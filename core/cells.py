"""The states of a grid cell: the fire's cellular automaton (world.fire) steps them, snapshots carry them
(protocol.payloads), recorders and viewers name and colour them.  Declared once, here in the bottom layer."""

EMPTY, VEGETATION, BURNING, BURNED = 0, 1, 2, 3
CELL_NAMES = ("empty", "vegetation", "burning", "burned")  # indexed by state
