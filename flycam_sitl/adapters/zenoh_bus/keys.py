"""Zenoh key layout of a fleet (documented in docs/zenoh.md): agent states by spatial cell.

Space (the mission frame, NED, m) is cut into cubic cells of size ``rho`` (the law's neighbourhood radius, so a
camera's neighbours are in the <= 27 cells around it); cell ``(ix, iy, iz) = floor(x / rho)``. Data keys (samples
carry the binary payloads of :mod:`flycam_sitl.adapters.zenoh_bus.codec`)::

    flycam/<fleet>/cell/<ix>/<iy>/<iz>/agent/<id>     AgentState of agent <id> (0-based camera index), ~1/dk Hz
    flycam/<fleet>/cell/<ix>/<iy>/<iz>/traffic/<id>   TrafficState of the vehicle of camera <id> while its agent is
                                                      gone, from a traffic bridge (its GCS link), ~10 Hz
    flycam/<fleet>/target/state                       TargetState of the tracked target, >= 25 Hz

Liveliness tokens (a leading ``@`` keeps them out of ``*``/``**`` matches on data keys)::

    @flycam/<fleet>/alive/cell/<ix>/<iy>/<iz>/agent/<id>   declared by agent <id> for the cell it publishes in
    @flycam/<fleet>/alive/target                           declared by the target process

``<fleet>`` is one key chunk: letters, digits, ``_`` and ``-`` only. Cell indices are integers (``-3`` is one chunk).
An agent subscribes to the cells within rho (plus a margin) of itself (:func:`cells_near`), agents and traffic of a
cell in one subscription (:func:`cell_states_in`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

DEFAULT_FLEET = "default"
_CHUNK = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
MAX_CELL = 10**6  # |index| bound: a key outside it is not one of ours

Cell = tuple[int, int, int]


def check_fleet(fleet: str) -> str:
    """Return ``fleet`` if it is a valid single key chunk, else raise ValueError naming the problem."""
    if not _CHUNK.match(fleet):
        raise ValueError(f"fleet name {fleet!r} must be 1-64 characters of [A-Za-z0-9_-]")
    return fleet


def _cell_chunks(cell: Cell) -> str:
    return f"{int(cell[0])}/{int(cell[1])}/{int(cell[2])}"


def cell_of(x: Sequence[float], size: float) -> Cell:
    """The cell of a position (m) for cells of ``size`` (m)."""
    return (math.floor(x[0] / size), math.floor(x[1] / size), math.floor(x[2] / size))


def cell_distance(x: Sequence[float], cell: Cell, size: float) -> float:
    """Distance (m) from ``x`` to the nearest point of ``cell`` (0 inside it)."""
    return math.sqrt(0.0 + _gap2(x[0], cell[0], size) + _gap2(x[1], cell[1], size) + _gap2(x[2], cell[2], size))


def cells_near(x: Sequence[float], radius: float, size: float) -> set[Cell]:
    """Every cell with a point within ``radius`` of ``x``."""
    # cell_distance's per-axis squares (_gap2) summed in its order, each computed once per axis, not per cell
    gaps = []
    for k in range(3):
        lo, hi = math.floor((x[k] - radius) / size), math.floor((x[k] + radius) / size)
        gaps.append([(c, _gap2(x[k], c, size)) for c in range(lo, hi + 1)])
    return {(i, j, k) for i, gi in gaps[0] for j, gj in gaps[1] for k, gk in gaps[2]
            if math.sqrt(0.0 + gi + gj + gk) <= radius}  # fmt: skip


def _gap2(xk: float, c: int, size: float) -> float:
    """Squared gap along one axis from coordinate ``xk`` to cell index ``c`` of ``size`` (0 inside it)."""
    lo = c * size
    gap = max(lo - xk, 0.0, xk - (lo + size))
    return gap * gap


def agent_state(fleet: str, cell: Cell, agent_id: int) -> str:
    return f"flycam/{check_fleet(fleet)}/cell/{_cell_chunks(cell)}/agent/{int(agent_id)}"


def agent_state_in(fleet: str, cell: Cell) -> str:
    """Every agent's state published in ``cell``."""
    return f"flycam/{check_fleet(fleet)}/cell/{_cell_chunks(cell)}/agent/*"


def cell_states_in(fleet: str, cell: Cell) -> str:
    """Every state published in ``cell``: agents' and traffic."""
    return f"flycam/{check_fleet(fleet)}/cell/{_cell_chunks(cell)}/*/*"


def traffic_state(fleet: str, cell: Cell, agent_id: int) -> str:
    return f"flycam/{check_fleet(fleet)}/cell/{_cell_chunks(cell)}/traffic/{int(agent_id)}"


def traffic_state_all(fleet: str) -> str:
    """Every traffic state, whatever its cell (the traffic bridge's own key space in the access control)."""
    return f"flycam/{check_fleet(fleet)}/cell/*/*/*/traffic/*"


def agent_state_all(fleet: str) -> str:
    """Every agent's state, whatever its cell (the target, the view, `fly`'s recorder)."""
    return f"flycam/{check_fleet(fleet)}/cell/*/*/*/agent/*"


def agent_state_any_cell(fleet: str, agent_id: int) -> str:
    """One agent's state in whichever cell (the access control's rule for what that agent may publish)."""
    return f"flycam/{check_fleet(fleet)}/cell/*/*/*/agent/{int(agent_id)}"


def target_state(fleet: str) -> str:
    return f"flycam/{check_fleet(fleet)}/target/state"


def agent_alive(fleet: str, cell: Cell, agent_id: int) -> str:
    return f"@flycam/{check_fleet(fleet)}/alive/cell/{_cell_chunks(cell)}/agent/{int(agent_id)}"


def agent_alive_in(fleet: str, cell: Cell) -> str:
    return f"@flycam/{check_fleet(fleet)}/alive/cell/{_cell_chunks(cell)}/agent/*"


def agent_alive_all(fleet: str) -> str:
    return f"@flycam/{check_fleet(fleet)}/alive/cell/*/*/*/agent/*"


def agent_alive_any_cell(fleet: str, agent_id: int) -> str:
    return f"@flycam/{check_fleet(fleet)}/alive/cell/*/*/*/agent/{int(agent_id)}"


def target_alive(fleet: str) -> str:
    return f"@flycam/{check_fleet(fleet)}/alive/target"


def _int_chunk(chunk: str, bound: int) -> int | None:
    digits = chunk[1:] if chunk.startswith("-") else chunk
    if not digits.isdigit() or len(digits) > 7:
        return None
    value = int(chunk)
    return value if abs(value) <= bound else None


def parse_agent_key(key: str) -> tuple[int, Cell] | None:
    """(agent id, cell) of an agent state or liveliness key, or None if ``key`` is not one."""
    return _parse_cell_key(key, "agent")


def parse_traffic_key(key: str) -> tuple[int, Cell] | None:
    """(agent id, cell) of a traffic state key, or None if ``key`` is not one."""
    parts = str(key).split("/")
    return _parse_cell_key(key, "traffic") if len(parts) == 8 else None


def _parse_cell_key(key: str, kind: str) -> tuple[int, Cell] | None:
    parts = str(key).split("/")
    if len(parts) == 8 and parts[0] == "flycam" and parts[2] == "cell" and parts[6] == kind:
        rest = parts[3:6] + parts[7:]
    elif len(parts) == 9 and parts[0] == "@flycam" and parts[2] == "alive" and parts[3] == "cell" \
            and parts[7] == kind:  # fmt: skip
        rest = parts[4:7] + parts[8:]
    else:
        return None
    agent_id = _int_chunk(rest[3], 999_999)
    if agent_id is None or agent_id < 0:
        return None
    idx = [_int_chunk(c, MAX_CELL) for c in rest[:3]]
    if idx[0] is None or idx[1] is None or idx[2] is None:
        return None
    return agent_id, (idx[0], idx[1], idx[2])


def agent_id_from_key(key: str) -> int | None:
    """The agent id in an agent state or liveliness key, or None if ``key`` is not one."""
    parsed = parse_agent_key(key)
    return None if parsed is None else parsed[0]

