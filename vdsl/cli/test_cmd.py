"""`vdslc test FILE.vol`: the properties of vdsl.testing over every declared field.

For each field and backend: the symbolic gradient (Jacobian for vectors) against Richardson
central differences at N points of the field's box (vdsl/testing/bounds.py), skipping and
counting points near kinks; the backend against the NumPy reference (docs/embedding.md);
|grad f| = 1 for fields declared sdf. A failing gradient is shrunk by hypothesis to a simple
point that still fails, printed with the values on each side of it and a `vdslc eval` line
that reproduces it. Exit status 1 when a property fails.
"""
from __future__ import annotations

import random
import shlex
import sys
import time

import numpy as np

DEFAULT_BACKENDS = ("c", "llvm", "opencl")


def _available(backend: str) -> bool:
    if backend != "opencl":
        return True
    try:
        import pyopencl as cl
        return any(p.get_devices() for p in cl.get_platforms())
    except Exception:                 # no OpenCL runtime here: the table says n/a
        return False


def _fmt(p) -> str:
    return ",".join(f"{v:.6g}" for v in np.asarray(p).reshape(-1))


def _shrink(field, fail_pts, bounds, examples: int, seed: int, **kw):
    """A hypothesis-shrunk point where the gradient check fails, or None. The search starts
    from the box of the failures found (plus a margin), so it finds one quickly."""
    from hypothesis import HealthCheck, Phase, find, settings
    from hypothesis.errors import NoSuchExample
    from vdsl.testing.checks import check_gradient
    from vdsl.testing.strategies import points
    lo = np.maximum(fail_pts.min(axis=0) - 0.05, np.asarray(bounds[0], float))
    hi = np.minimum(fail_pts.max(axis=0) + 0.05, np.asarray(bounds[1], float))
    fails = lambda p: not check_gradient(field, p[None], **kw).ok   # noqa: E731
    try:
        return find(points((lo, hi)), fails, random=random.Random(seed),
                    settings=settings(max_examples=max(200, 10 * examples), database=None,
                                      deadline=None, phases=[Phase.generate, Phase.shrink],
                                      suppress_health_check=list(HealthCheck)))
    except NoSuchExample:
        return None


def run_test(args) -> int:
    from vdsl.api.program import load
    from vdsl.cli.render import defines
    from vdsl.testing.bounds import field_bounds, uniform_points
    from vdsl.core.errors import VolError
    from vdsl.testing.checks import check_backends_agree, check_gradient, check_sdf
    from vdsl.testing.compiled import compile_program
    t0 = time.perf_counter()
    prog = load(args.file, **defines(args.define))
    names = args.field or list(prog.kinds)
    for n in names:
        prog._require(n)                  # a VolNameError with a suggestion
    backends = args.backend or [b for b in DEFAULT_BACKENDS if _available(b)]
    rows, failures = [], []
    compiled, broken = {}, {}
    for b in backends:          # one library per backend for all the fields
        try:
            compiled[b] = compile_program(prog, names, b, args.precision)
        except VolError:
            raise
        except Exception as exc:   # e.g. no OpenCL device: that column says n/a
            broken[b] = f"{type(exc).__name__}: {exc}"
    for name in names:
        kind = prog.kinds[name]
        bounds = field_bounds(prog, name)
        pts = uniform_points(bounds, args.examples, args.seed)
        agree = check_backends_agree(prog, name, pts, [b for b in backends if b in compiled],
                                     args.precision,
                                     fields={b: compiled[b][name] for b in compiled})
        agree.errors.update(broken)
        grads = []
        sdf = None
        for b in backends:
            if b in agree.errors:
                continue
            f = compiled[b][name]
            if kind in ("color", "matrix"):
                continue
            g = check_gradient(f, pts, hessian=False)
            grads.append((b, f, g))
            if kind == "sdf":
                s = check_sdf(f, pts)
                sdf = s if sdf is None or s.ratio > sdf.ratio else sdf
        worst = max(grads, key=lambda t: t[2].ratio, default=None)
        rows.append((name, kind, worst, agree, sdf))
        for b, f, g in grads:
            if not g.ok:
                failures.append(("gradient", name, b, f, g, bounds))
        if not agree.ok:
            failures.append(("backends", name, None, None, agree, bounds))
        if sdf is not None and not sdf.ok and args.strict_sdf:
            failures.append(("sdf", name, None, None, sdf, bounds))
    _table(rows, backends, args)
    for what, name, b, f, res, bounds in failures:
        print(f"\nFAIL {what} of '{name}'" + (f" on {b}" if b else "") + ":")
        print("  " + str(res).replace("\n", "\n  "))
        if what == "gradient":
            bad = res.failing
            p = _shrink(f, bad, bounds, args.examples, args.seed) if len(bad) else None
            if p is not None:
                from vdsl.testing.checks import check_gradient as cg
                shrunk = cg(f, p[None])
                print("  shrunk counterexample: " + str(shrunk).split("\n", 1)[-1].strip()
                      .replace("\n", "\n  "))
            else:
                p = res.point
            at = ",".join(repr(float(v)) for v in p)        # exact: the same point again
            print(f"  reproduce: vdslc eval {shlex.quote(args.file)} --field {name} --at {at}"
                  f" --grad --backend {b} --precision {args.precision}")
    n_sdf_bad = sum(1 for r in rows if r[4] is not None and not r[4].ok)
    if n_sdf_bad and not args.strict_sdf:
        print(f"\nnote: {n_sdf_bad} field(s) declared sdf have |grad f| != 1 somewhere "
              f"(--strict-sdf makes that a failure)")
    print(f"\n{len(names)} field(s), backends {', '.join(backends)}, {args.examples} points "
          f"each, {time.perf_counter() - t0:.1f} s: "
          f"{'FAILED' if failures else 'ok'}", file=sys.stderr)
    return 1 if failures else 0


def _table(rows, backends, args):
    head = ["field", "kind", "points", "skipped", "grad err", "err/tol", "worst at", "backends", "sdf"]
    out = []
    for name, kind, worst, agree, sdf in rows:
        if worst is None:
            g = ["-", "-", "-", "-", "-"]
            g[0] = str(agree.tried)
        else:
            r = worst[2]
            g = [str(r.tried), str(r.skipped), f"{r.error:.2g}", f"{r.ratio:.2g}",
                 f"({_fmt(r.point)})" if r.point is not None else "-"]
        ag = " ".join(f"{b}:{'ok' if agree.ratios.get(b, 2) <= 1 else 'FAIL'}"
                      if b not in agree.errors else f"{b}:n/a" for b in backends)
        sd = "-" if sdf is None else (f"yes ({sdf.deviation:.1g})" if sdf.ok
                                      else f"NO ({sdf.deviation:.2g})")
        out.append([name, kind] + g + [ag, sd])
    widths = [max(len(str(r[i])) for r in out + [head]) for i in range(len(head))]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)).rstrip())
    for r in out:
        print("  ".join(str(c).ljust(w) for c, w in zip(r, widths)).rstrip())


def add_parser(sub, common):
    t = sub.add_parser("test", help="property-test every field: gradients, backends, sdf")
    common(t)
    t.add_argument("--field", action="append", metavar="NAME", help="one field (repeatable; "
                   "default: every declaration)")
    t.add_argument("--examples", type=int, default=100, metavar="N", help="points per field")
    t.add_argument("--seed", type=int, default=0, metavar="S")
    t.add_argument("--backend", action="append", choices=["c", "llvm", "opencl"],
                   help="repeatable (default: every backend available here)")
    t.add_argument("--precision", choices=["float32", "float64"], default="float64")
    t.add_argument("--strict-sdf", action="store_true",
                   help="a field declared sdf whose |grad f| is not 1 fails the run")
    t.set_defaults(fn=run_test)
    return t
