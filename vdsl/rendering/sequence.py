"""Scale-out: render frame sequences, and frames split into tiles, on a Dask cluster.

    import vdsl
    res = vdsl.render_sequence("cloud.vol", "1-240", "out/cloud.####.exr")          # LocalCluster
    res = vdsl.render_sequence(text, range(8), "f.%04d.exr", scheduler="tcp://host:8786")
    res = vdsl.render_sequence("big.vol", [1], "big.exr", tiles="4x4")              # one frame, 16 tasks
    res = vdsl.render_sequence("cloud.vol", "1-8", "o.####.exr", workers=1)         # no Dask at all

What goes where (docs/distributed.md has the argument in full):

* A *task* is one frame, or one tile of one frame (then one more task per frame assembles the
  tiles and writes the file). Tasks carry the script's text, its params and the frame number,
  never a Program: each worker process loads and compiles each (source hash, params, backend)
  once and keeps it in a module-level cache (`_PROGRAMS`, bounded), so the tiles of a frame
  and retried tasks reuse it; the compiled C is also shared on disk by cbuild's cache.
* Failures: an exception in a task is retried `retries` times (Dask `retries=`); a worker that
  dies mid-task (segfault, OOM kill, os._exit) is replaced by its nanny and the scheduler
  reruns the task elsewhere (up to distributed's `allowed-failures`).
* Exactly once: a frame's file is written to a temporary sibling named after the run and then
  renamed over the output (os.replace, atomic on one file system), and carries the run id and
  frame number in its metadata; a rerun of a task whose frame already has this run's file does
  not write it again. At the end the client checks that every expected output exists, was
  written by this run for that frame, that no two frames share a path, and removes (and counts)
  the temporary files that killed attempts left, then checks none remain.
* Tiles: the marcher's jitter is keyed by (pixel index in the whole image, frame, seed) only
  (runtime_c/march.c vdsl_march_pixel), and a tile is rendered with the whole frame's
  parameters, so a tiled frame equals the single-process render bit for bit.
"""
from __future__ import annotations

import hashlib
import os
import re
import sys
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

__all__ = ["render_sequence", "parse_frames", "parse_tiles", "expand_pattern", "tile_rects",
           "SequenceResult", "SequenceError", "FrameSpecError", "cache_info"]


class FrameSpecError(ValueError):
    """A bad --frames / --tiles / output pattern (a usage error: vdslc exits 2)."""


class SequenceError(RuntimeError):
    """Some frames could not be rendered, or the final exactly-once check failed."""


class SchedulerUnreachable(SequenceError):
    """--scheduler names no scheduler that answers."""


# ------------------------------------------------------------------------------------------
# frames, tiles, output names
# ------------------------------------------------------------------------------------------
_RANGE = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*(?::\s*(\d+)\s*)?)?$")


def parse_frames(spec) -> list[int]:
    """'5' | '1-240' | '1-10:2' | comma-separated mixes ('1-3,7,10-20:5') -> frame numbers in
    order. Ranges are inclusive; frames are integers >= 0; a frame may appear only once. An
    iterable of ints is accepted as is (checked the same way)."""
    if isinstance(spec, str):
        text = spec.strip()
        if not text:
            raise FrameSpecError("empty frame list: expected N, A-B or A-B:STEP (e.g. 1-240)")
        frames: list[int] = []
        for part in text.split(","):
            m = _RANGE.match(part)
            if not m:
                raise FrameSpecError(f"bad frame range {part.strip()!r}: expected N, A-B or "
                                     f"A-B:STEP with whole numbers >= 0 (e.g. 1-240, 5, 1-10:2)")
            a = int(m.group(1))
            b = int(m.group(2)) if m.group(2) is not None else a
            step = int(m.group(3)) if m.group(3) is not None else 1
            if b < a:
                raise FrameSpecError(f"bad frame range {part.strip()!r}: the end {b} is before "
                                     f"the start {a}")
            if step < 1:
                raise FrameSpecError(f"bad frame range {part.strip()!r}: the step must be >= 1")
            frames.extend(range(a, b + 1, step))
    else:
        try:
            frames = [int(f) for f in spec]
        except (TypeError, ValueError):
            raise FrameSpecError(f"frames must be whole numbers, got {spec!r}") from None
        if not frames:
            raise FrameSpecError("empty frame list")
        if any(f < 0 for f in frames):
            raise FrameSpecError("frames must be >= 0")
    seen: set[int] = set()
    for f in frames:
        if f in seen:
            raise FrameSpecError(f"frame {f} is listed twice")
        seen.add(f)
    if len(frames) > 10_000_000:
        raise FrameSpecError(f"{len(frames)} frames is more than vdsl will schedule at once")
    return frames


def parse_tiles(spec) -> tuple[int, int] | None:
    """None | N (N row bands) | 'RxC' (R x C rectangles) -> (rows, cols)."""
    if spec is None:
        return None
    if isinstance(spec, tuple):
        r, c = spec
    elif isinstance(spec, int):
        r, c = spec, 1
    else:
        m = re.match(r"^\s*(\d+)\s*(?:[xX]\s*(\d+)\s*)?$", str(spec))
        if not m:
            raise FrameSpecError(f"bad tiles {spec!r}: expected N (row bands) or RxC "
                                 f"(rectangles), e.g. 8 or 4x4")
        r, c = int(m.group(1)), int(m.group(2) or 1)
    if r < 1 or c < 1:
        raise FrameSpecError(f"bad tiles {spec!r}: counts must be >= 1")
    return int(r), int(c)


def tile_rects(width: int, height: int, rows: int, cols: int) -> list[tuple[int, int, int, int]]:
    """(y0, y1, x0, x1) rectangles covering the image exactly once, top row first; empty
    ones (more tiles than pixels) are dropped."""
    ys = np.linspace(0, height, rows + 1).round().astype(int)
    xs = np.linspace(0, width, cols + 1).round().astype(int)
    return [(int(ys[i]), int(ys[i + 1]), int(xs[j]), int(xs[j + 1]))
            for i in range(rows) for j in range(cols)
            if ys[i + 1] > ys[i] and xs[j + 1] > xs[j]]


_HASHES = re.compile(r"#+")
_PRINTF = re.compile(r"%(0?)(\d*)d")


def has_frame_token(pattern: str) -> bool:
    return bool(_HASHES.search(pattern) or _PRINTF.search(pattern))


def expand_pattern(pattern: str, frame: int) -> str:
    """'out/cloud.####.exr' -> 'out/cloud.0007.exr' (as many digits as #s, more if needed);
    '%04d' and '%d' as in printf. A pattern without a token is returned unchanged."""
    out = _HASHES.sub(lambda m: f"{frame:0{len(m.group(0))}d}", pattern)
    return _PRINTF.sub(lambda m: (f"{frame:0{int(m.group(2))}d}" if m.group(1) and m.group(2)
                                  else f"{frame:{m.group(2) or ''}d}"), out)


def output_paths(pattern: str, frames: Sequence[int]) -> dict[int, Path]:
    if len(frames) > 1 and not has_frame_token(str(pattern)):
        raise FrameSpecError(f"the output {pattern!r} has no frame number: use #### (e.g. "
                             f"out/cloud.####.exr) or %04d to render {len(frames)} frames")
    paths = {f: Path(expand_pattern(str(pattern), f)) for f in frames}
    seen: dict[Path, int] = {}
    for f, p in paths.items():
        k = p.resolve()
        if k in seen:
            raise FrameSpecError(f"frames {seen[k]} and {f} would both write {p}")
        seen[k] = f
    return paths


# ------------------------------------------------------------------------------------------
# worker side: the per-process program cache and the tasks
# ------------------------------------------------------------------------------------------
_PROGRAMS: "OrderedDict[tuple, object]" = OrderedDict()
_CACHE_MAX = 16
_STATS = {"hits": 0, "misses": 0}


@dataclass(frozen=True)
class Job:
    """What every task of a run needs, as plain picklable data."""
    source: str
    name: str
    backend: str = "c"
    width: int | None = None
    height: int | None = None
    precision: str | None = None
    threads: int = 1
    run_id: str = ""
    quality: str | None = None      # a preset of vdsl/scene/quality.py, applied after loading

    @property
    def source_hash(self) -> str:
        return hashlib.sha256(self.source.encode()).hexdigest()


def _params_key(params: dict) -> tuple:
    return tuple(sorted((str(k), float(v)) for k, v in params.items()))


def cached_program(job: Job, params: dict):
    """This process's Program for (source hash, params, backend), loaded and its scene
    compiled once; least recently used entries beyond _CACHE_MAX are dropped."""
    from vdsl.api.program import loads
    from vdsl.rendering.frame import _scenes, compile_scene
    key = (job.source_hash, _params_key(params), job.backend, job.quality)
    prog = _PROGRAMS.get(key)
    if prog is not None:
        _STATS["hits"] += 1
        _PROGRAMS.move_to_end(key)
        return prog
    _STATS["misses"] += 1
    prog = loads(job.source, name=job.name, **params)
    if job.quality is not None:
        from vdsl.scene.quality import apply_quality
        prog = apply_quality(prog, job.quality)
    precision = job.precision or prog.checked.render.precision or "float32"
    compile_scene(prog, job.backend, precision, job.threads)
    _PROGRAMS[key] = prog
    while len(_PROGRAMS) > _CACHE_MAX:
        _, old = _PROGRAMS.popitem(last=False)
        for k in [k for k in _scenes if k[0] == old.key]:
            del _scenes[k]
    return prog


def _remember(job: Job, params: dict, prog) -> None:
    key = (job.source_hash, _params_key(params), job.backend, job.quality)
    if job.quality is not None:
        from vdsl.scene.quality import apply_quality
        prog = apply_quality(prog, job.quality)
    if key not in _PROGRAMS:
        _PROGRAMS[key] = prog


def clear_cache() -> None:
    """Forget this process's programs (and their compiled scenes)."""
    from vdsl.rendering.frame import _scenes
    for prog in _PROGRAMS.values():
        for k in [k for k in _scenes if k[0] == prog.key]:
            del _scenes[k]
    _PROGRAMS.clear()


def cache_info() -> dict:
    """{'pid', 'hits', 'misses', 'size'} of this process's program cache."""
    return {"pid": os.getpid(), "hits": _STATS["hits"], "misses": _STATS["misses"],
            "size": len(_PROGRAMS)}


def _frame_params(params: dict, frame: int) -> dict:
    p = dict(params)
    p["frame"] = frame
    return p


def _metadata(job: Job, prog, frame: int, extra: dict | None = None) -> dict:
    r = prog.checked.render
    md = {"vdsl.source": job.name, "vdsl.backend": job.backend,
          "vdsl.precision": job.precision or r.precision or "float32",
          "vdsl.kappa": str(r.kappa), "vdsl.step": str(r.step),
          "vdsl.frame": str(frame), "vdsl.run": job.run_id}
    md.update(extra or {})
    return md


def render_tile(job: Job, params: dict, frame: int, rect) -> np.ndarray:
    """Task: the rectangle (y0, y1, x0, x1) of the frame, as float32 (h, w, 4)."""
    from vdsl.rendering.frame import render_region
    prog = cached_program(job, _frame_params(params, frame))
    y0, y1, x0, x1 = rect
    img = render_region(prog, y0, y1, x0, x1, backend=job.backend, width=job.width,
                        height=job.height, precision=job.precision, threads=job.threads)
    return img.rgba


def _written_by_run(path: Path, run_id: str, frame: int) -> bool:
    """Does `path` hold this run's file for this frame (a complete file: it got there by a
    rename)?"""
    if not path.is_file():
        return False
    try:
        if path.suffix.lower() == ".png":
            from PIL import Image as PILImage
            with PILImage.open(path) as im:
                md = dict(im.info)
        else:
            import OpenEXR
            with OpenEXR.File(str(path), header_only=True) as f:
                md = dict(f.header())
    except Exception:
        return False
    return md.get("vdsl.run") == run_id and md.get("vdsl.frame") == str(frame)


def _tmp_name(path: Path, run_id: str) -> Path:
    return path.with_name(f".{path.name}.vdsl-{run_id}-{uuid.uuid4().hex[:12]}{path.suffix}")


def write_frame(img, path, run_id: str, frame: int, hook: Callable | None = None) -> dict:
    """Write the frame once: temporary sibling (named after the run), then os.replace.
    Returns {'written': bool, 'reused': bool}: reused when this run's file is already there
    (a rerun of a task whose first attempt got as far as the rename)."""
    path = Path(path)
    if _written_by_run(path, run_id, frame):
        return {"written": False, "reused": True}
    from vdsl.core.fileio import atomic_writer
    atomic_writer(path, img.write, tmp=_tmp_name(path, run_id),   # a run-named temporary
                  before_replace=(lambda t: hook("tmp-written", frame, str(t))) if hook else None)
    if hook is not None:
        hook("renamed", frame, str(path))
    return {"written": True, "reused": False}


def _record(frame: int, path, t0: float, w: dict, tiles: int = 0) -> dict:
    import socket
    return {"frame": frame, "path": str(path), "seconds": time.perf_counter() - t0,
            "pid": os.getpid(), "host": socket.gethostname(), "tiles": tiles, **w}


def render_frame_task(job: Job, params: dict, frame: int, path: str,
                      hook: Callable | None = None) -> dict:
    """Task: render one whole frame and write it (exactly once, see write_frame)."""
    from vdsl.formats.image import Image
    from vdsl.rendering.frame import render
    t0 = time.perf_counter()
    if hook is not None:
        hook("start", frame, path)
    p = Path(path)
    if _written_by_run(p, job.run_id, frame):
        return _record(frame, path, t0, {"written": False, "reused": True})
    prog = cached_program(job, _frame_params(params, frame))
    img = render(prog, backend=job.backend, width=job.width, height=job.height,
                 precision=job.precision, threads=job.threads)
    out = Image(img.rgba, {**img.metadata, **_metadata(job, prog, frame)}, img.attributes)
    return _record(frame, path, t0, write_frame(out, p, job.run_id, frame, hook))


def assemble_frame_task(job: Job, params: dict, frame: int, path: str, rects, hook, *tiles) -> dict:
    """Task: put the tiles of one frame together and write it."""
    from vdsl.formats.image import Image
    t0 = time.perf_counter()
    if hook is not None:
        hook("start", frame, path)
    p = Path(path)
    if _written_by_run(p, job.run_id, frame):
        return _record(frame, path, t0, {"written": False, "reused": True}, len(rects))
    H = max(r[1] for r in rects)
    W = max(r[3] for r in rects)
    rgba = np.zeros((H, W, 4), dtype=np.float32)
    for (y0, y1, x0, x1), t in zip(rects, tiles):
        rgba[y0:y1, x0:x1] = t
    prog = cached_program(job, _frame_params(params, frame))
    md = _metadata(job, prog, frame, {"vdsl.tiles": str(len(rects))})
    from vdsl.rendering.frame import frame_attributes
    attrs = frame_attributes(prog, job.width, job.height)
    return _record(frame, path, t0, write_frame(Image(rgba, md, attrs), p, job.run_id, frame, hook),
                   len(rects))


def _probe():
    """An empty task (for measuring the round trip through the cluster)."""
    return os.getpid()


# ------------------------------------------------------------------------------------------
# client side
# ------------------------------------------------------------------------------------------
@dataclass
class SequenceResult:
    outputs: dict[int, Path]                 # frame -> file
    records: list[dict]                      # one per frame, from the task that finished it
    wall_seconds: float
    mode: str                                # "in-process" | "local-cluster" | "scheduler ADDR"
    workers: int
    tiles: int = 0                           # tiles per frame (0: whole frames)
    orphans_removed: list[str] = field(default_factory=list)   # temp files of killed attempts

    @property
    def reused(self) -> list[int]:
        return [r["frame"] for r in self.records if r.get("reused")]


class _Progress:
    """'frames done/total, ETA' on stderr: tqdm if installed, else one rewritten line; silent
    when stderr is not a terminal (unless forced)."""

    def __init__(self, total: int, enabled: bool | None):
        if enabled is None:
            enabled = hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
        self.total, self.done, self.enabled = total, 0, bool(enabled)
        self.t0 = time.perf_counter()
        self.bar = None
        if self.enabled:
            try:
                from tqdm import tqdm
                self.bar = tqdm(total=total, unit="frame", file=sys.stderr, desc="vdslc render")
            except ImportError:
                self.bar = None

    def update(self, n: int = 1):
        self.done += n
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(n)
            return
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done) if self.done else float("nan")
        sys.stderr.write(f"\rvdslc render: {self.done}/{self.total} frames, "
                         f"{el:.0f} s elapsed, ETA {eta:.0f} s   ")
        sys.stderr.flush()

    def close(self):
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.close()
        else:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _read_source(path_or_text) -> tuple[str, str]:
    """(text, name): a Path, or a str naming an existing file, is read; other text is the
    script itself."""
    if isinstance(path_or_text, Path) or (isinstance(path_or_text, str) and "\n" not in path_or_text
                                          and os.path.isfile(path_or_text)):
        from vdsl.core.errors import VolError
        p = Path(path_or_text)
        try:
            return p.read_text(), str(path_or_text)
        except OSError as exc:
            raise VolError(f"cannot read {p}: {exc.strerror or exc}", None, str(p)) from None
    if isinstance(path_or_text, str) and (path_or_text.endswith(".vol") and "\n" not in path_or_text):
        from vdsl.core.errors import VolError
        raise VolError(f"cannot read {path_or_text}: No such file or directory", None, path_or_text)
    return str(path_or_text), "<string>"


def _orphans(paths: Iterable[Path], run_id: str) -> list[Path]:
    out = []
    for d in {p.parent for p in paths}:
        if d.is_dir():
            out += [q for q in d.iterdir() if f".vdsl-{run_id}-" in q.name]
    return sorted(out)


def verify_outputs(outputs: dict[int, Path], records: list[dict], run_id: str) -> list[str]:
    """The exactly-once check: removes this run's orphaned temporary files (from attempts
    killed between write and rename) and returns their names; raises SequenceError if a frame
    is missing, reported twice, written by another run, or a temporary file survives."""
    problems = []
    counts: dict[int, int] = {}
    for r in records:
        counts[r["frame"]] = counts.get(r["frame"], 0) + 1
    for f in outputs:
        if counts.get(f, 0) != 1:
            problems.append(f"frame {f} was reported {counts.get(f, 0)} times")
    for f, p in outputs.items():
        if not p.is_file():
            problems.append(f"frame {f}: {p} is missing")
        elif not _written_by_run(p, run_id, f):
            problems.append(f"frame {f}: {p} was not written by this run")
    removed = []
    for q in _orphans(outputs.values(), run_id):
        try:
            q.unlink()
            removed.append(str(q))
        except FileNotFoundError:
            pass
    left = _orphans(outputs.values(), run_id)
    if left:
        problems.append(f"temporary files remain: {', '.join(map(str, left))}")
    if problems:
        raise SequenceError("the sequence is incomplete: " + "; ".join(problems))
    return removed


def _in_process(job, params, frames, outputs, rects, progress, hook):
    records = []
    for f in frames:
        if rects is None:
            rec = render_frame_task(job, params, f, str(outputs[f]), hook)
        else:
            tiles = [render_tile(job, params, f, r) for r in rects]
            rec = assemble_frame_task(job, params, f, str(outputs[f]), rects, hook, *tiles)
        records.append(rec)
        progress.update()
    return records


def _on_cluster(client, job, per_frame, frames, outputs, rects, progress, hook, retries):
    from distributed import as_completed
    futs = []
    for f in frames:
        params = per_frame[f]
        base = f"vdsl-{job.run_id}-{f}"
        if rects is None:
            fut = client.submit(render_frame_task, job, params, f, str(outputs[f]), hook,
                                key=f"{base}-frame", retries=retries, pure=False)
        else:
            tiles = [client.submit(render_tile, job, params, f, r, key=f"{base}-tile{i}",
                                   retries=retries, pure=False)
                     for i, r in enumerate(rects)]
            fut = client.submit(assemble_frame_task, job, params, f, str(outputs[f]), rects,
                                hook, *tiles, key=f"{base}-write", retries=retries, pure=False)
        futs.append(fut)
    records, failed = [], []
    for fut in as_completed(futs):
        try:
            records.append(fut.result())
        except Exception as exc:            # noqa: BLE001 - reported below
            failed.append((fut.key, exc))
        progress.update()
    if failed:
        from vdsl.core.errors import VolError
        for _, exc in failed:
            if isinstance(exc, VolError):
                raise exc
        key, exc = failed[0]
        raise SequenceError(f"{len(failed)} of {len(frames)} frames failed after {retries} "
                            f"retries; the first ({key}): {type(exc).__name__}: {exc}")
    return records


def local_cluster(workers: int | None = None):
    """A LocalCluster with one single-threaded worker process per core (or `workers`)."""
    import logging

    from distributed import LocalCluster
    return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                        processes=True, dashboard_address=None, silence_logs=logging.CRITICAL)


def render_sequence(path_or_text, frames, output_pattern, *, params: dict | Callable | None = None,
                    backend: str = "c", width: int | None = None, height: int | None = None,
                    precision: str | None = None, tiles=None, workers: int | None = None,
                    scheduler: str | None = None, client=None, retries: int = 3,
                    threads: int | None = None, progress: bool | None = None,
                    hook: Callable | None = None, connect_timeout: float = 10,
                    quality: str | None = None) -> SequenceResult:
    """Render `frames` of a script to `output_pattern` (#### or %04d: the frame number).

    path_or_text: a .vol path or the script's text. frames: '1-240', '1-10:2', '5', or ints.
    params: overrides of the script's params, a dict or a function frame -> dict (called
    here, on the client); `frame` is set per frame. tiles: None (whole frames), N (row bands)
    or 'RxC' (rectangles). Where the tasks run: `client` (a distributed.Client), else
    `scheduler` ('tcp://HOST:PORT'), else `workers=1` in this process without Dask, else a
    LocalCluster of `workers` (default: one per core) single-threaded processes. threads: marcher
    threads per task (default 1 on a cluster, all cores in process). retries: reruns of a
    failed task. hook(stage, frame, path): called in the task at 'start', 'tmp-written' and
    'renamed' (for fault-injection tests; must be picklable). Raises VolError for an error
    in the script, FrameSpecError for bad frames/tiles/pattern, SequenceError when frames
    are missing after the retries."""
    t_start = time.perf_counter()
    frames = parse_frames(frames)
    grid = parse_tiles(tiles)
    outputs = output_paths(str(output_pattern), frames)
    text, name = _read_source(path_or_text)
    per_frame = {f: dict(params(f) if callable(params) else (params or {})) for f in frames}
    for f, p in per_frame.items():
        p.pop("frame", None)
    # check the script on the client first (exit 1 with the usual message, before any cluster)
    from vdsl.api.program import loads
    from vdsl.rendering.frame import scene_objects
    probe = loads(text, name=name, **_frame_params(per_frame[frames[0]], frames[0]))
    _, _, _, settings = scene_objects(probe, width, height)
    rects = None
    if grid is not None:
        rects = tile_rects(settings.width, settings.height, *grid)
    in_process = client is None and scheduler is None and workers == 1
    run_id = uuid.uuid4().hex[:12]
    job = Job(text, name, backend, width, height, precision,
              int(threads or ((os.cpu_count() or 1) if in_process else 1)), run_id, quality)
    if in_process:        # the client's check of frame 1 is also its first task's program
        _remember(job, _frame_params(per_frame[frames[0]], frames[0]), probe)
    bar = _Progress(len(frames), progress)
    try:
        if in_process:
            records = []
            for f in frames:
                records += _in_process(job, per_frame[f], [f], outputs, rects, bar, hook)
            mode, nworkers = "in-process", 1
        else:
            own_cluster = own_client = None
            try:
                if client is None:
                    from distributed import Client
                    if scheduler is not None:
                        try:
                            own_client = client = Client(scheduler, timeout=connect_timeout)
                        except (OSError, TimeoutError) as exc:
                            raise SchedulerUnreachable(
                                f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
                        mode = f"scheduler {scheduler}"
                    else:
                        own_cluster = local_cluster(workers)
                        own_client = client = Client(own_cluster)
                        mode = "local-cluster"
                else:
                    mode = "client"
                nworkers = len(client.scheduler_info(n_workers=-1)["workers"]) \
                    if _takes_n_workers() else len(client.scheduler_info()["workers"])
                records = _on_cluster(client, job, per_frame, frames, outputs, rects, bar,
                                      hook, retries)
            finally:
                if own_client is not None:
                    own_client.close()
                if own_cluster is not None:
                    own_cluster.close()
    finally:
        bar.close()
    removed = verify_outputs(outputs, records, run_id)
    order = {f: i for i, f in enumerate(frames)}
    records.sort(key=lambda r: order[r["frame"]])
    return SequenceResult(outputs, records, time.perf_counter() - t_start, mode, nworkers,
                          len(rects) if rects else 0, removed)


def _takes_n_workers() -> bool:
    import inspect

    from distributed import Client
    try:
        return "n_workers" in inspect.signature(Client.scheduler_info).parameters
    except (TypeError, ValueError):
        return False
