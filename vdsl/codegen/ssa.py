"""Linearise the DAG once into SSA: the form every backend reads.

Instructions are in dependency order; each names one node. Values used once (and not outputs)
are marked `inline`, so the C-style renderer folds them into their user's expression; the
rest get names. Constants and variables are operands, never instructions. LLVM reads the same
list and ignores the inline marks (every instruction is an SSA value there anyway).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from vdsl.ir.node import Node, topo_order

MAX_INLINE_DEPTH = 24  # keep generated expressions shallow enough for every C compiler


@dataclass
class Instr:
    name: str
    node: Node
    inline: bool = False

    @property
    def op(self) -> str:
        return self.node.op


@dataclass
class SSA:
    instrs: list[Instr]
    outputs: list[Node]
    index: dict[int, Instr] = field(default_factory=dict)  # node id -> instruction

    def operand(self, node: Node):
        """('const', v) | ('var', name) | ('instr', Instr)"""
        if node.op == "const":
            return ("const", node.attr)
        if node.op == "var":
            return ("var", node.attr)
        return ("instr", self.index[id(node)])

    @property
    def ops_count(self) -> int:
        return len(self.instrs)


def linearise(outputs: list[Node], prefix: str = "t") -> SSA:
    order = [n for n in topo_order(outputs) if n.op not in ("const", "var")]
    uses: dict[int, int] = {}
    for n in order:
        for a in n.args:
            uses[id(a)] = uses.get(id(a), 0) + 1
    for o in outputs:
        uses[id(o)] = uses.get(id(o), 0) + 2  # outputs are always named
    depth: dict[int, int] = {}
    instrs: list[Instr] = []
    index: dict[int, Instr] = {}
    for i, n in enumerate(order):
        d = 1 + max((depth.get(id(a), 0) for a in n.args), default=0)
        inline = uses.get(id(n), 0) == 1 and d < MAX_INLINE_DEPTH
        depth[id(n)] = d if inline else 0
        ins = Instr(f"{prefix}{i}", n, inline)
        instrs.append(ins)
        index[id(n)] = ins
    return SSA(instrs, list(outputs), index)
