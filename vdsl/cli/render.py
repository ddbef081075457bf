"""`vdslc render`: one frame (rendering/frame.py), or frames and tiles on Dask
(rendering/sequence.py, docs/distributed.md)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from vdsl.api.program import load
from vdsl.formats.image import read_exr
from vdsl.lang.check import parse_define
from vdsl.rendering.frame import Timings, render
from vdsl.rendering.sequence import (FrameSpecError, SchedulerUnreachable, SequenceError,
                                     output_paths, parse_frames, parse_tiles, render_sequence)


# the backends whose marcher writes deep samples (the C marcher: runtime_c/march.c)
DEEP_BACKENDS = ("c", "llvm")


def resolve_backend(args) -> bool:
    """Fill args.backend (the fastest available when --backend is absent) and args.backend_why
    (what --stats prints); False, after saying why on stderr, when no backend can run here.
    Resolved once here, so that every tile and frame of a sequence renders with the same one."""
    deep = getattr(args, "deep", None)
    if args.backend is not None:
        if deep and args.backend not in DEEP_BACKENDS:
            print(f"vdslc: usage error: --deep needs the {' or '.join(DEEP_BACKENDS)} backend: "
                  f"the {args.backend} marcher writes flat images only", file=sys.stderr)
            return False
        args.backend_why = "given with --backend"
        return True
    from vdsl.rendering.backend_choice import RENDER_ORDER, default_backend
    try:
        if deep:       # the fastest of the backends that march deep samples
            args.backend, why = default_backend(tuple(b for b in RENDER_ORDER if b in DEEP_BACKENDS))
            args.backend_why = why + "; --deep: c and llvm only"
        else:
            args.backend, args.backend_why = default_backend()
    except RuntimeError as exc:
        print(f"vdslc: error: {exc}", file=sys.stderr)
        return False
    return True


def backend_line(args) -> str:
    """The --stats line naming the backend that ran, aligned with Timings.report's rows."""
    return f"{'backend':<8} {args.backend} ({getattr(args, 'backend_why', 'given with --backend')})"


def defines(items) -> dict[str, float]:
    """The -D NAME=VALUE options as script parameters."""
    return dict(parse_define(text) for text in items or ())


def render_frame(args) -> int:
    prog = load(args.file, **defines(args.define))
    timings = Timings()
    deep = getattr(args, "deep", None)
    img = render(prog, backend=args.backend, width=args.width, height=args.height,
                 threads=args.threads or None, timings=timings, quality=getattr(args, "quality", None),
                 **({"deep": True} if deep else {}))
    t = time.perf_counter()
    img.write(args.output)
    if args.preview:
        img.write_png(args.preview)
    if deep:
        img.deep.write(deep)
    timings.add("write", time.perf_counter() - t)
    if img.nan_report:
        print(f"vdslc: warning: {img.nan_report}", file=sys.stderr)
    if args.stats:
        print(backend_line(args), file=sys.stderr)
        print(timings.report(), file=sys.stderr)
    return 0


def render_frames(args) -> int:
    params = defines(args.define)
    if getattr(args, "deep", None):
        print("vdslc: usage error: --deep renders one frame in this process: give it without "
              "--frames, --tiles, --scheduler and --workers", file=sys.stderr)
        return 2
    if args.frames is not None and "frame" in params:
        print("vdslc: usage error: give the frame with --frames or with -D frame=N, not both",
              file=sys.stderr)
        return 2
    try:
        frames = parse_frames(args.frames) if args.frames is not None else \
            [int(params.pop("frame", 0))]
        if args.preview and len(frames) > 1:
            raise FrameSpecError("--preview is for a single frame")
        if args.workers is not None and args.workers < 1:
            raise FrameSpecError("--workers must be >= 1")
        if args.retries < 0:
            raise FrameSpecError("--retries must be >= 0")
        if args.workers is not None and args.scheduler:
            raise FrameSpecError("--workers starts a local cluster; with --scheduler the "
                                 "cluster's workers are used")
        parse_tiles(args.tiles)
        output_paths(args.output, frames)
    except FrameSpecError as exc:
        print(f"vdslc: usage error: {exc}", file=sys.stderr)
        return 2
    try:
        res = render_sequence(Path(args.file), frames, args.output, params=params,
                              backend=args.backend, width=args.width, height=args.height,
                              tiles=args.tiles, workers=args.workers, scheduler=args.scheduler,
                              retries=args.retries, threads=args.threads or None,
                              progress=False if args.no_progress else None,
                              quality=getattr(args, "quality", None))
    except SchedulerUnreachable as exc:
        print(f"vdslc: usage error: {exc}", file=sys.stderr)
        return 2
    except SequenceError as exc:
        print(f"vdslc: error: {exc}", file=sys.stderr)
        return 3
    if args.preview:
        read_exr(res.outputs[frames[0]]).write_png(args.preview)
    if res.orphans_removed:
        print(f"vdslc: note: removed {len(res.orphans_removed)} temporary file(s) left by "
              f"killed attempts", file=sys.stderr)
    if args.stats:
        print(backend_line(args), file=sys.stderr)
        secs = sorted(r["seconds"] for r in res.records)
        print(f"{len(res.records)} frames ({res.tiles or 'no'} tiles each) on {res.workers} "
              f"worker(s), {res.mode}: {res.wall_seconds:.2f} s wall, median task "
              f"{secs[len(secs) // 2] * 1e3:.1f} ms; {len(res.reused)} reused", file=sys.stderr)
    return 0
