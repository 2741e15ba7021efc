"""The switch graph's vocabulary: primitive ids (a library id, or a primitive made for one query) and the
two kinds of edge, a segment traversal and a switch. The graph itself is a NetworkX DiGraph whose nodes are
primitive endpoints ``(primitive, s)`` and whose edges hold one attribute, ``edge`` (library/data.py builds
the library's, planners/attach.py a query's)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathgraph.library.segment import SegmentData


@dataclass(frozen=True, slots=True)
class QueryPrimitive:
    """A primitive made for one query, not stored in the library: its ``role`` ("current", "direct",
    "direct-curve", "start", "start-line", "goal", "goal-line", "approach", "approach-in", "start-bridge",
    "fallback", "smoothed", ...), the library configuration or piece ``index`` it was made for, the approach
    ``retreat`` it leads to or from and a ``tag``; ``str()`` is its name in plans ("now-start-line-3",
    "approach1-4", "approach1-in", "fallback-2")."""

    role: str
    index: int | None = None
    retreat: int | None = None
    tag: str = ""

    def __str__(self) -> str:
        head, dash, rest = self.role.partition("-")
        name = f"{self.tag}{head}{'' if self.retreat is None else self.retreat}{dash}{rest}"
        return name if self.index is None else f"{name}-{self.index}"


#: A primitive of a route: a library primitive's id, or one made for the query.
PrimitiveId = int | QueryPrimitive


def primitive_name(pid: PrimitiveId) -> int | str:
    """``pid`` as plans write it: the library id, or the query primitive's name."""
    return str(pid) if isinstance(pid, QueryPrimitive) else pid


@dataclass(frozen=True, slots=True, eq=False)
class SegmentEdge:
    """A segment of ``primitive`` traversed from its first to its last s, with its ``segment`` data."""

    primitive: PrimitiveId
    segment: SegmentData


@dataclass(frozen=True, slots=True)
class SwitchEdge:
    """A switch: ṡ_b = ``ratio`` · ṡ_a at speed (eqs. 12-13), or stop-only (``ratio`` None)."""

    ratio: float | None

    @property
    def at_speed(self) -> bool:
        return self.ratio is not None
