"""The machine line every benchmark page starts with."""
from __future__ import annotations

import os
import platform
import subprocess


def cpu_model() -> str:
    model = platform.processor() or "unknown CPU"
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return model


def describe() -> str:
    return f"{cpu_model()}, {os.cpu_count()} CPUs (lscpu)"
