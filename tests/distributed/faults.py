"""Fault injection for the scale-out tests: hooks that render_sequence calls in the task
(hook(stage, frame, path)), pickled by value so that worker processes need not import tests/."""
from __future__ import annotations

import os
from pathlib import Path


class FailOnce:
    """At `stage` of frame `frame`, the first attempt (claimed by creating a marker file
    atomically) either kills the worker process (os._exit(1)) or raises."""

    def __init__(self, marker_dir, frame: int, stage: str, how: str = "exit"):
        self.marker_dir, self.frame, self.stage, self.how = str(marker_dir), frame, stage, how

    def __call__(self, stage, frame, path):
        if stage != self.stage or frame != self.frame:
            return
        marker = Path(self.marker_dir) / f"failed-{frame}-{stage}"
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return                          # a later attempt: let it through
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        if self.how == "exit":
            os._exit(1)
        raise RuntimeError(f"injected failure at {stage} of frame {frame}")


class Count:
    """Appends one line per call to a log file (which attempts reached which stage)."""

    def __init__(self, log):
        self.log = str(log)

    def __call__(self, stage, frame, path):
        with open(self.log, "a") as f:
            f.write(f"{os.getpid()} {stage} {frame}\n")


class Both:
    """Calls each hook in turn (the last given first)."""

    def __init__(self, *hooks):
        self.hooks = hooks

    def __call__(self, *a):
        for h in reversed(self.hooks):
            h(*a)
