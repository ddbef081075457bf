"""vdslc: the command line (CONTRACT.md §2).

Exit status: 0 success; 1 an error in the script (FILE:LINE:COL: error: ... on stderr, with
the source line and a caret); 2 a usage error; 3 an internal error (a bug in vdsl, reported in
one paragraph, never a traceback unless VDSL_TRACEBACK=1).
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np

from vdsl.core.errors import InternalError, VolError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors: exit 2, as argparse does, with our wording
        self.print_usage(sys.stderr)
        print(f"vdslc: usage error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _load(args):
    from vdsl.api.program import load
    from vdsl.cli.render import defines
    return load(args.file, **defines(getattr(args, "define", None)))


def cmd_check(args) -> int:
    from vdsl.lang.check import describe
    prog = _load(args)
    width = max((len(n) for n, _ in describe(prog.checked)), default=0)
    for name, kind in describe(prog.checked):
        if kind == "particles":
            kind = prog.particle_summary(name)      # 'particles  N points: attributes'
        print(f"{name:<{width}}  {kind}")
    return 0


def cmd_emit(args) -> int:
    prog = _load(args)
    if args.stats:
        names = [args.field] if args.field else list(prog.kinds)
        print("field            kind    nodes  simplified  grad+primal  simplified", file=sys.stderr)
        for n in names:
            s = prog.stats(n)
            g = "-" if s.grad_nodes is None else f"{s.grad_nodes:>11}  {s.grad_nodes_simplified:>10}"
            print(f"{n:<16} {s.kind:<7} {s.nodes:>5}  {s.nodes_simplified:>10}  {g}", file=sys.stderr)
    if args.explain:
        from vdsl.scene.effects import explain
        print(explain(prog), file=sys.stderr)
    text = prog.emit(args.target, field=args.field, precision=args.precision)
    if args.output:
        from vdsl.core.fileio import atomic_write_text
        atomic_write_text(args.output, text)
        if args.target == "c" and (args.field or not getattr(prog.checked, "volumes", None)):
            hdr = os.path.splitext(args.output)[0] + ".h"
            atomic_write_text(hdr, prog.emit("h", field=args.field, precision=args.precision))
    else:
        sys.stdout.write(text)
    return 0


def _parse_point(text: str) -> np.ndarray:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3:
        print(f"vdslc: usage error: --at wants X,Y,Z (three numbers), got {text!r}", file=sys.stderr)
        raise SystemExit(2)
    return np.array([vals])


def cmd_eval(args) -> int:
    prog = _load(args)
    pt = _parse_point(args.at)
    f = prog.field(args.field, backend=args.backend, precision=args.precision)
    out = f.grad(pt) if args.grad else f(pt)
    vals = np.asarray(out[0]).reshape(-1)
    print(" ".join(f"{v:.9g}" for v in vals))
    return 0


def cmd_render(args) -> int:
    from vdsl.cli.render import resolve_backend
    if not resolve_backend(args):
        return 2
    if (args.frames is not None or args.tiles is not None or args.scheduler is not None
            or args.workers is not None):
        from vdsl.cli.render import render_frames   # docs/distributed.md
        return render_frames(args)
    from vdsl.cli.render import render_frame
    return render_frame(args)


def _frames_arg(text: str) -> str:
    from vdsl.rendering.sequence import FrameSpecError, parse_frames
    try:
        parse_frames(text)
    except FrameSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _tiles_arg(text: str) -> str:
    from vdsl.rendering.sequence import FrameSpecError, parse_tiles
    try:
        parse_tiles(text)
    except FrameSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def cmd_bench(args) -> int:
    from vdsl.cli.bench import run_bench
    return run_bench(args.what, quick=args.quick, out=args.output)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vdslc", description="Compile and render .vol volumetric field scripts.")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)
    sub.required = True

    def common(sp, field_required=False):
        sp.add_argument("file", help="the .vol script")
        sp.add_argument("-D", dest="define", action="append", metavar="NAME=VALUE",
                        help="override a param (repeatable)")

    c = sub.add_parser("check", help="check a script and print each declaration's kind")
    common(c)
    c.set_defaults(fn=cmd_check)

    e = sub.add_parser("emit", help="print generated code")
    common(e)
    e.add_argument("--target", choices=["c", "opencl", "llvm"], default="c")
    e.add_argument("--field", help="one field (default: every declaration)")
    e.add_argument("-o", "--output", help="write to a file (C also writes the .h beside it)")
    e.add_argument("--precision", choices=["float32", "float64"], default="float32")
    e.add_argument("--explain", action="store_true", help="list the scene's effects and why")
    e.add_argument("--stats", action="store_true", help="node counts before/after simplification")
    e.set_defaults(fn=cmd_emit)

    v = sub.add_parser("eval", help="evaluate a field at a point")
    common(v)
    v.add_argument("--field", required=True)
    v.add_argument("--at", required=True, metavar="X,Y,Z")
    v.add_argument("--grad", action="store_true", help="the symbolic gradient instead")
    v.add_argument("--backend", choices=["llvm", "c", "opencl", "numpy"], default="llvm")
    v.add_argument("--precision", choices=["float32", "float64"], default="float64")
    v.set_defaults(fn=cmd_eval)

    r = sub.add_parser("render", help="render the scene to an EXR image")
    common(r)
    r.add_argument("-o", "--output", required=True, help="OUT.exr")
    r.add_argument("--backend", choices=["c", "opencl", "llvm"], default=None,
                   help="default: the fastest available here (vdsl/rendering/backend_choice.py; "
                        "--stats says which ran and why)")
    r.add_argument("--width", type=int)
    r.add_argument("--height", type=int)
    r.add_argument("--preview", help="also write a tone-mapped PNG here")
    r.add_argument("--deep", metavar="DEEP.exr",
                   help="also write a deep EXR here: at most deep_samples volume samples per "
                        "pixel (docs/deep.md; backends c and llvm)")
    r.add_argument("--stats", action="store_true", help="print the time of each phase")
    r.add_argument("--quality", choices=["draft", "preview", "final"], default=None,
                   help="preset (docs/accuracy.md): scales the script's step and DSM voxel, "
                        "sets transmittance, jitter and threshold")
    r.add_argument("--threads", type=int, default=0,
                   help="CPU threads (default: all cores; 1 per task on a cluster)")
    r.add_argument("--frames", type=_frames_arg, metavar="SPEC",
                   help="render a sequence: 1-240, 5, 1-10:2 or a comma list; -o then names "
                        "each frame with #### or %%04d (docs/distributed.md)")
    r.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="send the frames/tiles as tasks to this Dask scheduler")
    r.add_argument("--workers", type=int, metavar="N",
                   help="local Dask workers (default: one per core); 1: no Dask, in process")
    r.add_argument("--tiles", type=_tiles_arg, metavar="N|RxC",
                   help="split each frame into N row bands or R x C rectangles, one task each")
    r.add_argument("--retries", type=int, default=3, metavar="N",
                   help="reruns of a failed task (default 3)")
    r.add_argument("--no-progress", action="store_true",
                   help="no progress line on stderr (it is off anyway when stderr is not a "
                        "terminal)")
    r.set_defaults(fn=cmd_render)

    b = sub.add_parser("bench", help="benchmarks and the accuracy/time study")
    b.add_argument("what", choices=["fields", "compile", "accuracy"])
    b.add_argument("--quick", action="store_true")
    b.add_argument("-o", "--output", default="out/bench")
    b.set_defaults(fn=cmd_bench)

    from vdsl.cli.test_cmd import add_parser as add_test   # vdslc test (docs/testing.md)
    add_test(sub, common)
    from vdsl.cli.export import add_parser as add_export   # vdslc export (docs/interop.md)
    add_export(sub, common)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.fn(args)
    except VolError as exc:
        print(exc.format_all(), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("vdslc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug: say so plainly, never a raw traceback
        if os.environ.get("VDSL_TRACEBACK"):
            raise
        kind = "internal error" if not isinstance(exc, InternalError) else "internal error"
        print(f"vdslc: {kind}: {type(exc).__name__}: {exc}\n"
              f"(this is a bug in vdsl, not in your script; rerun with VDSL_TRACEBACK=1 for details)",
              file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
