"""Ground-station commands on the world (pure): a mode the world sets for one drone before a tick.

``rtl`` and ``return`` put the drone in return-to-base mode; the step keeps it there until the base has
serviced it (refuelled and reloaded), exactly as a low battery does.  ``hold`` keeps the drone on its cell,
hovering (its battery drains at the hover cost) and dropping nothing, until ``search`` or a return; a low
battery (or an empty payload, with ``return_when_empty``) still sends it home.  ``search`` takes a drone out
of return or hold mode.  ``hold`` and ``search`` are refused while the battery or payload would send the drone
straight back.  `emberswarm run` applies them
as they arrive from `emberswarm mavlink` and writes them, with their ticks, to DIR/commands.jsonl;
`emberswarm sim --commands` applies the same ones at the same ticks, so both give the same world.
"""

from __future__ import annotations

from core.actions import MODE_HOLD, MODE_RETURN, MODE_SEARCH

from .state import WorldState

COMMAND_NAMES = ("rtl", "return", "search", "hold")


def apply_command(state: WorldState, drone: int, command: str) -> str | None:
    """Apply ``command`` to drone ``drone`` (its 1-based id) in place, before tick ``state.tick``.

    Returns None when applied, else why not (and the state is unchanged)."""
    if command not in COMMAND_NAMES:
        raise ValueError(f"unknown command {command!r}: one of {', '.join(COMMAND_NAMES)}")
    i = int(drone) - 1
    if not 0 <= i < state.n_drones or not state.alive[i]:
        return "not flying"
    if command in ("rtl", "return"):
        state.mode[i] = MODE_RETURN
        return None
    d = state.static.cfg.drones
    if state.battery[i] < d.return_battery:
        return "battery low"
    if d.return_when_empty and state.payload[i] <= 0:
        return "payload empty"
    if command == "hold":
        state.mode[i] = MODE_HOLD
    elif state.mode[i] in (MODE_RETURN, MODE_HOLD):
        state.mode[i] = MODE_SEARCH
    return None
