"""One spec per project message (emberswarm.xml's EMBER_*): what the XML cannot say, said once.

The XML gives each message its id and its fields: their names, types, order and meaning.  A
:class:`MessageSpec` adds what only we know: who may send it (``source``), the Zenoh key that carries it
(``key``, a row of protocol.keys.KEYS), each field's range where its wire type's is too wide (``checks``),
which of the modelled link's directions has frames of its size (``link``) and, for the messages that are
a drone's observation and action, which array of ``core.observation.Observations`` /
``core.actions.Actions`` each field is (``rows``).  Derived from the XML and these, and written nowhere
else:

- the range checks of every frame received (``codec.validate_message``) and built;
- the builders (``protocol.messages.frame``), the observation's bulk packer and its unpacker, the action's
  (``protocol.observation_codec``);
- the frame sizes of the modelled link (``comms.link.frame_bytes``);
- docs/PROTOCOL.md's field tables (:func:`markdown_table`, checked by tests/protocol/test_specs.py).

Adding a field to a message touches the XML and, when its type's range is not its range, its check here.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from core.observation import PATCH
from protocol import constants as C
from protocol import dialect, keys

_M = dialect.load()  # the generated module: message ids
_WINDOW_SIDE = 7  # the 7x7 masks: bit row*7+col, row = dy+3, col = dx+3
_MASK_LIMIT = 1 << C.MASK_BITS
_CENTRE_BIT = 1 << (3 * _WINDOW_SIDE + 3)


# ---------------------------------------------------------------------------------------------- checks
# A check says why a value is out of range (or None); ``rows`` does the same for a column of values at once
# (the world's bulk packer).  ``text`` is its column in docs/PROTOCOL.md.


@dataclass(frozen=True)
class Between:
    lo: int
    hi: int

    @property
    def text(self) -> str:
        return f"{self.lo}..{self.hi}"

    def error(self, name: str, value, msg) -> str | None:
        return None if self.lo <= value <= self.hi else f"{name} {value} outside {self.lo}..{self.hi}"

    def rows(self, values: np.ndarray, cols: dict) -> np.ndarray:
        return (values < self.lo) | (values > self.hi)


@dataclass(frozen=True)
class AtMost:
    hi: int

    @property
    def text(self) -> str:
        return f"<= {self.hi}"

    def error(self, name: str, value, msg) -> str | None:
        return None if value <= self.hi else f"{name} {value} > {self.hi}"

    def rows(self, values: np.ndarray, cols: dict) -> np.ndarray:
        return values > self.hi


@dataclass(frozen=True)
class Below:
    """Smaller than another field of the same message (a cell inside the grid)."""

    other: str

    @property
    def text(self) -> str:
        return f"< {self.other}"

    def error(self, name: str, value, msg) -> str | None:
        limit = getattr(msg, self.other)
        return None if value < limit else f"{name} {value} outside 0..{self.other} - 1 = {limit - 1}"

    def rows(self, values: np.ndarray, cols: dict) -> np.ndarray:
        return values >= cols[self.other]


def _outside_radius(radius: int) -> int:
    return sum(1 << (row * _WINDOW_SIDE + col) for row in range(_WINDOW_SIDE) for col in range(_WINDOW_SIDE)
               if max(abs(row - 3), abs(col - 3)) > radius)


_OUTSIDE = {r: _outside_radius(r) for r in range(4)}


@dataclass(frozen=True)
class Mask:
    """A 7x7 bit field: no bit above 48; ``centre_free``: the centre bit (the drone itself) is 0; ``radius``:
    no bit outside the window of radius <that field's value>."""

    centre_free: bool = False
    radius: str | None = None

    @property
    def text(self) -> str:
        return "bits < 49" + (", centre bit 24 = 0" if self.centre_free else "") + (
            f", none outside `{self.radius}`" if self.radius else "")

    def error(self, name: str, value, msg) -> str | None:
        if value >= _MASK_LIMIT:
            return f"{name} mask uses bits above 48"
        if self.centre_free and value & _CENTRE_BIT:
            return f"{name} mask has the centre bit set"
        if self.radius is not None and value & _OUTSIDE.get(getattr(msg, self.radius), 0):
            return f"{name} mask has bits outside the radius {getattr(msg, self.radius)}"
        return None

    def rows(self, values: np.ndarray, cols: dict) -> np.ndarray:
        bad = values >= _MASK_LIMIT
        if self.centre_free:
            bad |= (values & _CENTRE_BIT) != 0
        if self.radius is not None:
            outside = np.array([_OUTSIDE.get(int(r), 0) for r in np.asarray(cols[self.radius]).reshape(-1)],
                               dtype=np.uint64)
            bad |= (values & outside) != 0
        return bad


@dataclass(frozen=True)
class Finite:
    text = "finite"

    def error(self, name: str, value, msg) -> str | None:
        return None if math.isfinite(value) else f"{name} is not finite"

    def rows(self, values: np.ndarray, cols: dict) -> np.ndarray:
        return ~np.isfinite(values)


@dataclass(frozen=True)
class Printable:
    """A char field of printable ASCII, NUL padded (read before pymavlink decodes it as text)."""

    text = "printable ASCII"

    def error(self, name: str, value, msg) -> str | None:
        raw = getattr(msg, f"_{name}_raw", value)
        raw = (raw if isinstance(raw, bytes) else str(raw).encode("utf-8")).split(b"\0", 1)[0]
        return None if all(0x20 <= b <= 0x7E for b in raw) else f"{name} is not printable ASCII"

    def rows(self, values: np.ndarray, cols: dict) -> np.ndarray:
        raise NotImplementedError("char fields are built one message at a time")


@dataclass(frozen=True)
class ZeroUnless:
    """0 unless another field has a given value (a drone id only with status OK)."""

    other: str
    value: int

    @property
    def text(self) -> str:
        return f"0 unless {self.other} = {self.value}"

    def error(self, name: str, value, msg) -> str | None:
        other = getattr(msg, self.other)
        return None if value == 0 or other == self.value else f"{name} {value} with {self.other} {other}"

    def rows(self, values: np.ndarray, cols: dict) -> np.ndarray:
        return (values != 0) & (np.asarray(cols[self.other]) != self.value)


Check = Between | AtMost | Below | Mask | Finite | Printable | ZeroUnless


# ---------------------------------------------------------------------------------------------- rows
@dataclass(frozen=True)
class Row:
    """Which array of Observations (or Actions) a field is, in one row of it.

    ``per_message``: one value for all rows (an Observations scalar, e.g. ``tick``); ``shape``: the row's
    shape where the wire has a flat array (a 5x5 patch); ``mask``: a (7, 7) bool window the wire packs into
    a bit field; ``dtype``: the array's dtype once decoded."""

    attr: str
    dtype: type = np.int64
    per_message: bool = False
    shape: tuple[int, ...] = ()
    mask: bool = False


# ---------------------------------------------------------------------------------------------- messages
DRONE, WORLD = "drone", "world"  # who may send a message: a drone's system id (1..250), the world's (251)


@dataclass(frozen=True)
class MessageSpec:
    name: str  # the XML's message name
    key: str  # the protocol.keys kind that carries it
    source: str | None  # DRONE, WORLD or None (anyone: the sender is checked by who receives it)
    about: str  # one line for docs/PROTOCOL.md: who sends it to whom, and when
    checks: dict[str, tuple[Check, ...]] = field(default_factory=dict)  # field -> its checks
    rows: dict[str, Row] = field(default_factory=dict)  # field -> its Observations/Actions array
    source_row: str | None = None  # the Observations array that the source system id is
    link: str | None = None  # the modelled link direction (comms.link) whose frames have this size

    @property
    def msgid(self) -> int:
        return getattr(_M, f"MAVLINK_MSG_ID_{self.name}")

    def source_error(self, sysid: int) -> str | None:
        if self.source == DRONE and not C.DRONE_ID_MIN <= sysid <= C.DRONE_ID_MAX:
            return (f"{self.name} from system {sysid}: drone messages need a drone id "
                    f"{C.DRONE_ID_MIN}..{C.DRONE_ID_MAX}")
        if self.source == WORLD and sysid != C.SYSID_WORLD:
            return f"{self.name} from system {sysid}, not the world ({C.SYSID_WORLD})"
        return None

    def error(self, msg, sysid: int) -> str | None:
        """Why a message (anything with the fields as attributes) from ``sysid`` is out of range, or None."""
        why = self.source_error(sysid)
        if why is not None:
            return why
        for name, error in self._errors:
            why = error(name, getattr(msg, name), msg)
            if why is not None:
                return why
        return None

    @functools.cached_property
    def _errors(self) -> tuple:
        """(field, bound check) pairs in order: every received frame goes through :meth:`error`."""
        return tuple((name, check.error) for name, checks in self.checks.items() for check in checks)


_DRONE_ID = Between(C.DRONE_ID_MIN, C.DRONE_ID_MAX)
_GRID_CELL = (AtMost(C.GRID_MAX - 1),)  # a cell of any grid: events name no grid

SPECS: tuple[MessageSpec, ...] = (
    MessageSpec(
        "EMBER_OBSERVATION", keys.DRONE_DOWN, DRONE,
        "World to drone, system = drone id, component 1. Field for field one row of `Observations`; its "
        "`drone_id` is not a field but the frame's source system.",
        checks={"grid": (Between(C.GRID_MIN, C.GRID_MAX),), "x": (Below("grid"),), "y": (Below("grid"),),
                "seen": (Mask(),), "burning": (Mask(),), "drones": (Mask(centre_free=True),),
                "energy": (AtMost(C.MAX_ENERGY),), "mode": (AtMost(C.MAX_MODE),), "reward": (Finite(),)},
        rows={"tick": Row("tick", per_message=True), "x": Row("x"), "y": Row("y"),
              "grid": Row("grid", per_message=True),
              "rho_fire": Row("rho_fire", np.uint16, shape=(PATCH, PATCH)),
              "rho_cov": Row("rho_cov", np.uint16, shape=(PATCH, PATCH)),
              "seen": Row("seen", bool, mask=True), "burning": Row("burning", bool, mask=True),
              "drones": Row("drones", bool, mask=True), "payload": Row("payload"), "energy": Row("energy"),
              "cooldown": Row("cooldown"), "mode": Row("mode"), "reward": Row("reward", np.float32),
              "n_new": Row("n_new", shape=(8,))},
        source_row="drone_id", link="down"),
    MessageSpec(
        "EMBER_ACTION", keys.DRONE_UP, DRONE, "Drone to world, component 191: one drone's `Actions` row.",
        checks={"move": (AtMost(C.MAX_MOVE),), "drop": (AtMost(1),)},
        rows={"tick": Row("tick", per_message=True), "move": Row("move"), "drop": Row("drop", bool),
              "policy_version": Row("policy_version", per_message=True)}),
    MessageSpec(
        "EMBER_FIRE_DETECTION", keys.WORLD_EVENTS, DRONE,
        "The world, from the drone's system id, in the tick a drone starts to see fire (none the tick "
        "before). One map report on the modelled up link has its size (`comms.link.frame_bytes(\"up\")`).",
        checks={"x": _GRID_CELL, "y": _GRID_CELL, "burning": (Mask(radius="radius"),), "radius": (Between(1, 3),)},
        link="up"),
    MessageSpec(
        "EMBER_PAYLOAD_DROP", keys.WORLD_EVENTS, DRONE,
        "The world, from the drone's system id, for every drop.",
        checks={"x": _GRID_CELL, "y": _GRID_CELL, "radius": (AtMost(3),)}),
    MessageSpec(
        "EMBER_JOIN_REQUEST", keys.WORLD_JOIN, None, "Sent from system 254 (unassigned) to the join queryable.",
        checks={"requested_id": (AtMost(C.DRONE_ID_MAX),), "role": (Between(1, 3),), "name": (Printable(),)}),
    MessageSpec(
        "EMBER_JOIN_REPLY", keys.WORLD_JOIN, WORLD, "The world's answer to a join request.",
        checks={"drone_id": (AtMost(C.DRONE_ID_MAX), ZeroUnless("status", C.JOIN_OK)), "status": (AtMost(4),)}),
    MessageSpec(
        "EMBER_TICK", keys.WORLD_TICK, WORLD, "The world's lockstep clock, once a tick.",
        checks={"flags": (AtMost(C.TICK_EPISODE_END | C.TICK_RESET),)}),
    MessageSpec(
        "EMBER_MAP_GOSSIP", keys.DRONE_PEER, DRONE,
        "From the system of the drone that broadcasts it (`link.mode = gossip`, docs/COMMS.md): one drone's "
        "map report of one tick, which gives its pheromone deposits.",
        checks={"origin": (_DRONE_ID,), "x": _GRID_CELL, "y": _GRID_CELL, "burning": (Mask(),)},
        link="peer"),
)
BY_NAME = {s.name: s for s in SPECS}


def by_link(direction: str) -> MessageSpec:
    """The message whose frames the modelled link's ``direction`` (up, down, peer) carries."""
    for s in SPECS:
        if s.link == direction:
            return s
    raise KeyError(f"no message on the link's {direction!r} direction")


def xml_fields(spec: MessageSpec, xml_path: Path = dialect.XML_PATH) -> list[tuple[str, str, str]]:
    """(name, type, description) of each field of ``spec``'s message, in the XML's order."""
    for msg in ElementTree.parse(xml_path).getroot().iter("message"):
        if msg.get("name") == spec.name:
            return [(f.get("name"), f.get("type"), " ".join((f.text or "").split())) for f in msg.iter("field")]
    raise KeyError(f"{spec.name} is not a message of {xml_path}")


def markdown_table(spec: MessageSpec, xml_path: Path = dialect.XML_PATH) -> str:
    """docs/PROTOCOL.md's table of one message: every field of the XML, its type, its meaning, its checks."""
    rows = ["| field | type | meaning (emberswarm.xml) | checked on decode |", "|---|---|---|---|"]
    for name, ftype, about in xml_fields(spec, xml_path):
        checks = ", ".join(c.text for c in spec.checks.get(name, ())) or "-"
        rows.append(f"| {name} | {ftype.replace('_t', '')} | {about} | {checks} |")
    return "\n".join(rows)


def markdown_tables(xml_path: Path = dialect.XML_PATH) -> str:
    """Every project message's heading, source and table, for docs/PROTOCOL.md."""
    out = []
    for spec in SPECS:
        size = getattr(_M, f"MAVLink_{spec.name.lower()}_message").unpacker.size
        sender = {DRONE: " From a drone's system id (1..250).", WORLD: " From the world's system id (251)."}
        out += [f"**{spec.name} ({spec.msgid})**, {size} B, on `{keys.template(spec.key)}`. {spec.about}"
                f"{sender.get(spec.source, '')}", "",
                markdown_table(spec, xml_path), ""]
    return "\n".join(out).rstrip("\n")
