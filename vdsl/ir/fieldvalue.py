"""A lowered field: its kind and its scalar components (IR nodes).

scalar|sdf: 1 component; vector|color: 3; matrix: 9, row-major (m[i][j] = comps[3*i + j]).
The linear algebra here is on components only; every operation is an IR node.
"""
from __future__ import annotations

from dataclasses import dataclass

from vdsl.ir import build as B
from vdsl.ir.node import VARS, Node
from vdsl.ir.rewrite import substitute

NCOMP = {"scalar": 1, "sdf": 1, "vector": 3, "color": 3, "matrix": 9}


@dataclass(frozen=True)
class FieldValue:
    kind: str
    comps: tuple[Node, ...]

    def __post_init__(self):
        assert len(self.comps) == NCOMP[self.kind], (self.kind, len(self.comps))

    @property
    def s(self) -> Node:
        """The one component of a scalar or sdf."""
        assert len(self.comps) == 1
        return self.comps[0]

    def as_kind(self, kind: str) -> "FieldValue":
        return FieldValue(kind, self.comps)

    def map(self, f) -> "FieldValue":
        return FieldValue(self.kind, tuple(f(c) for c in self.comps))

    def compose(self, X: tuple[Node, Node, Node]) -> "FieldValue":
        """self ∘ X (eq. 1.11): substitute X's components for x, y, z."""
        return FieldValue(self.kind, tuple(substitute(self.comps, dict(zip("xyz", X)))))


def scalar(n, kind: str = "scalar") -> FieldValue:
    return FieldValue(kind, (B._n(n),))


def vector(a, b, c, kind: str = "vector") -> FieldValue:
    return FieldValue(kind, (B._n(a), B._n(b), B._n(c)))


POSITION = FieldValue("vector", VARS)


# ---- component algebra ---------------------------------------------------------------------

def vdot(u, v) -> Node:
    return B.sum_(B.mul(a, b) for a, b in zip(u, v))


def vlen(u) -> Node:
    return B.sqrt(vdot(u, u))


def vsub(u, v):
    return tuple(B.sub(a, b) for a, b in zip(u, v))


def vadd(u, v):
    return tuple(B.add(a, b) for a, b in zip(u, v))


def vscale(s, u):
    return tuple(B.mul(s, a) for a in u)


def vcross(u, v):
    return (B.sub(B.mul(u[1], v[2]), B.mul(u[2], v[1])),
            B.sub(B.mul(u[2], v[0]), B.mul(u[0], v[2])),
            B.sub(B.mul(u[0], v[1]), B.mul(u[1], v[0])))


def mat_vec(m, v):
    return tuple(B.sum_(B.mul(m[3 * i + j], v[j]) for j in range(3)) for i in range(3))


def vec_mat(v, m):
    return tuple(B.sum_(B.mul(v[i], m[3 * i + j]) for i in range(3)) for j in range(3))


def mat_mat(a, b):
    return tuple(B.sum_(B.mul(a[3 * i + k], b[3 * k + j]) for k in range(3))
                 for i in range(3) for j in range(3))


def transpose(m):
    return tuple(m[3 * j + i] for i in range(3) for j in range(3))


def outer(u, v):
    return tuple(B.mul(u[i], v[j]) for i in range(3) for j in range(3))


def const_vec(v) -> tuple[Node, Node, Node]:
    return tuple(B._n(float(c)) for c in v)  # type: ignore[return-value]
