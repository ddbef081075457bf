"""Self-contained C and OpenCL sources: `#include "file"` replaced by the file's text."""
from __future__ import annotations

import re
from pathlib import Path
from typing import Sequence

from vdsl.core.errors import InternalError


def inline_includes(text: str, dirs: Sequence[Path], _seen: set | None = None) -> str:
    """Replace #include "file" (found in dirs) by the file's text, each file once (the
    headers are guarded anyway); <...> includes are left alone."""
    seen = set() if _seen is None else _seen
    out = []
    for line in text.splitlines():
        m = re.match(r'\s*#\s*include\s+"([^"]+)"', line)
        if m:
            fname = m.group(1)
            for d in dirs:
                p = Path(d) / fname
                if p.is_file():
                    break
            else:
                raise InternalError(f"#include \"{fname}\" not found in {list(map(str, dirs))}")
            if fname not in seen:
                seen.add(fname)
                out.append(f"/* ---- {fname} ---- */")
                out.append(inline_includes(p.read_text(), dirs, seen))
            continue
        out.append(line)
    return "\n".join(out)
