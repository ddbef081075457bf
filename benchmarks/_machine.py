"""What every benchmark page shares: the machine line it starts with, and writing it as its
own section of docs/performance.md."""
from __future__ import annotations

import os
import platform
import re
import subprocess
from pathlib import Path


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


def write_section(path: Path, text: str) -> None:
    """Replace the section of path that text's first line ("## Name") heads, up to the next
    "## " heading; append it if absent (create the file if missing)."""
    heading = text.splitlines()[0]
    doc = path.read_text() if path.exists() else "# Performance\n\n"
    m = re.search(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", doc, re.M | re.S)
    if m:
        doc = doc[:m.start()] + text + "\n" + doc[m.end():]
    else:
        doc = doc.rstrip("\n") + "\n\n" + text + "\n"
    path.write_text(doc)
