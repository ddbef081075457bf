"""Point clouds other tools write: PLY (ASCII, binary little/big endian), CSV with a header
row, NumPy .npz, and plain arrays from Python -- read into one attribute table.

    read_particles(path) -> dict[str, np.ndarray]       raises ParticleFileError
    from_arrays(mapping, source) -> dict[str, np.ndarray]

The table always has `position` (N, 3) float64, `radius` (N,), `color` (N, 3), `velocity`
(N, 3), `age` (N,) float64 and `id` (N,) int64; attributes the file lacks get defaults
(radius 1 as Houdini's pscale, white, still, age 0, id = row number). Further attributes keep
their names: scalars (N,), vectors (N, 3). Column names are mapped the way Houdini and Blender
write them: x y z -> position; red green blue (integer types scaled to [0, 1]) or r g b or
Cd_r.. -> color; vx vy vz, v_x.. -> velocity; nx ny nz -> normal; pscale, radiusPP -> radius;
any NAME_x NAME_y NAME_z (also NAME[0..2], NAME.x.., NAMEx..) -> the vector NAME.

Pure file parsing: the caller turns ParticleFileError into a located script error. Nothing is
returned unless the whole file was read and checked (no partial tables).
"""
from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np

__all__ = ["ParticleFileError", "read_particles", "read_ply", "read_csv", "read_npz",
           "from_arrays", "STANDARD"]

STANDARD = ("position", "radius", "color", "velocity", "age", "id")


class ParticleFileError(ValueError):
    """What is wrong in a particle file (the message names the place in the file)."""


# ---- naming ---------------------------------------------------------------------------------
_VECTOR_ALIASES = {"": "position", "p": "position", "pos": "position", "position": "position",
                   "v": "velocity", "vel": "velocity", "velocity": "velocity",
                   "cd": "color", "color": "color", "colour": "color", "col": "color",
                   "rgb": "color", "rgbpp": "color", "n": "normal", "normal": "normal"}
_SCALAR_ALIASES = {"radius": "radius", "radiuspp": "radius", "pscale": "radius",
                   "age": "age", "id": "id"}
_SUFFIXES = (("_x", "_y", "_z"), ("[0]", "[1]", "[2]"), ("[x]", "[y]", "[z]"), (".x", ".y", ".z"),
             ("_0", "_1", "_2"), ("x", "y", "z"), ("_r", "_g", "_b"), ("[r]", "[g]", "[b]"))
_WORD = re.compile(r"[^A-Za-z0-9_]")


def _ident(name: str) -> str:
    s = _WORD.sub("_", name.strip())
    return s if s and not s[0].isdigit() else f"_{s}"


def _group(names: list[str]) -> tuple[dict[str, tuple[str, str, str]], list[str]]:
    """(vector attribute -> its three column names, the remaining scalar columns)."""
    present = set(names)
    vectors: dict[str, tuple[str, str, str]] = {}
    used: set[str] = set()
    low = {n.lower(): n for n in names}
    for trio in (("red", "green", "blue"), ("r", "g", "b"), ("diffuse_red", "diffuse_green", "diffuse_blue")):
        if all(t in low for t in trio) and "color" not in vectors:
            vectors["color"] = tuple(low[t] for t in trio)
            used.update(vectors["color"])
    for n in names:
        for sx, sy, sz in _SUFFIXES:
            if n in used or not n.endswith(sx):
                continue
            base = n[: len(n) - len(sx)]
            cols = (base + sx, base + sy, base + sz)
            if not all(c in present and c not in used for c in cols):
                continue
            if sx == "x" and base == "" or sx == "x" and base.lower() in _VECTOR_ALIASES or sx != "x":
                key = _VECTOR_ALIASES.get(base.lower(), _ident(base) if base else "position")
                if key in vectors:
                    continue
                vectors[key] = cols
                used.update(cols)
    return vectors, [n for n in names if n not in used]


def _assemble(columns: dict[str, np.ndarray], int_scale: dict[str, float], source: str) -> dict:
    """Columns (all of one length) -> the attribute table, defaults filled in, checked."""
    names = list(columns)
    vectors, scalars = _group(names)
    if "position" not in vectors:
        shown = ", ".join(names) if names else "none"
        raise ParticleFileError(f"{source}: no position: expected properties x, y, z "
                                f"(or position_x ..), found {shown}")
    n = len(columns[names[0]])
    out: dict[str, np.ndarray] = {}
    for key, cols in vectors.items():
        arr = np.stack([np.asarray(columns[c], dtype=np.float64) / int_scale.get(c, 1.0)
                        for c in cols], axis=1)
        out[key] = arr
    for c in scalars:
        key = _SCALAR_ALIASES.get(c.lower(), _ident(c))
        if key in out:
            continue
        out[key] = np.asarray(columns[c], dtype=np.float64)
    return _finish(out, n, source)


def _finish(out: dict[str, np.ndarray], n: int, source: str) -> dict:
    pos = out["position"]
    bad = ~np.isfinite(pos).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ParticleFileError(f"{source}: the position of point {i} is {tuple(pos[i].tolist())}: "
                                f"positions must be finite ({int(bad.sum())} are not)")
    if "id" in out:
        ids = out["id"]
        if not (np.isfinite(ids).all() and np.all(ids == np.round(ids))):
            i = int(np.argmax(~(np.isfinite(ids) & (ids == np.round(ids)))))
            raise ParticleFileError(f"{source}: the id of point {i} is {ids[i]!r}: ids must be integers")
        out["id"] = ids.astype(np.int64)
    else:
        out["id"] = np.arange(n, dtype=np.int64)
    out.setdefault("radius", np.ones(n))
    out.setdefault("color", np.ones((n, 3)))
    out.setdefault("velocity", np.zeros((n, 3)))
    out.setdefault("age", np.zeros(n))
    for k, v in out.items():
        if k != "id":
            out[k] = np.ascontiguousarray(v, dtype=np.float64)
    return {k: out[k] for k in (*STANDARD, *sorted(set(out) - set(STANDARD)))}


# ---- PLY ------------------------------------------------------------------------------------
_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
              "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
              "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
              "float64": "f8"}
_TYPE_LIST = "char uchar short ushort int uint float double (or int8 .. float64)"


def _ply_type(t: str, prop: str, source: str, line: int) -> str:
    code = _PLY_TYPES.get(t)
    if code is None:
        raise ParticleFileError(f"{source}: header line {line}: property '{prop}' has unknown "
                                f"type '{t}' (PLY types: {_TYPE_LIST})")
    return code


def read_ply(data: bytes, source: str = "<ply>") -> dict:
    if not data.startswith(b"ply"):
        raise ParticleFileError(f"{source}: not a PLY file (it does not start with 'ply')")
    end = re.search(rb"end_header[ \t]*\r?\n", data)
    if end is None:
        raise ParticleFileError(f"{source}: the PLY header has no 'end_header' line")
    header = data[: end.start()].decode("ascii", "replace").splitlines()
    fmt = None
    elements: list[list] = []      # [name, count, props, header line]; prop = (name, code) | (name, cnt, item)
    for ln, raw in enumerate(header, start=1):
        words = raw.split()
        if not words or words[0] in ("ply", "comment", "obj_info"):
            continue
        if words[0] == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise ParticleFileError(f"{source}: header line {ln}: unknown format "
                                        f"'{' '.join(words[1:])}' (ascii, binary_little_endian, "
                                        "binary_big_endian)")
            fmt = words[1]
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise ParticleFileError(f"{source}: header line {ln}: expected 'element NAME COUNT'")
            elements.append([words[1], int(words[2]), [], ln])
        elif words[0] == "property":
            if not elements:
                raise ParticleFileError(f"{source}: header line {ln}: a property before any element")
            if len(words) >= 2 and words[1] == "list":
                if len(words) != 5:
                    raise ParticleFileError(f"{source}: header line {ln}: expected "
                                            "'property list COUNT_TYPE ITEM_TYPE NAME'")
                elements[-1][2].append((words[4], _ply_type(words[2], words[4], source, ln),
                                        _ply_type(words[3], words[4], source, ln)))
            else:
                if len(words) != 3:
                    raise ParticleFileError(f"{source}: header line {ln}: expected 'property TYPE NAME'")
                elements[-1][2].append((words[2], _ply_type(words[1], words[2], source, ln)))
        else:
            raise ParticleFileError(f"{source}: header line {ln}: unknown header keyword '{words[0]}'")
    if fmt is None:
        raise ParticleFileError(f"{source}: the PLY header has no 'format' line")
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise ParticleFileError(f"{source}: no 'vertex' element (elements: {', '.join(names) or 'none'})")
    body = data[end.end():]
    header_lines = data[: end.end()].count(b"\n")
    if fmt == "ascii":
        cols, scale = _ply_ascii(body, elements, source, header_lines)
    else:
        cols, scale = _ply_binary(body, elements, "<" if fmt == "binary_little_endian" else ">", source)
    return _assemble(cols, scale, source)


def _vertex_columns(props, values: dict, source: str):
    for p in props:
        if len(p) == 3:
            raise ParticleFileError(f"{source}: the vertex property '{p[0]}' is a list; point "
                                    "attributes must be single numbers")
    scale = {}
    for name, code in props:
        if name.lower() in ("red", "green", "blue", "alpha", "r", "g", "b", "diffuse_red",
                            "diffuse_green", "diffuse_blue") and code[0] == "u":
            scale[name] = float(np.iinfo(np.dtype(code)).max)
    return values, scale


def _ply_ascii(body: bytes, elements, source: str, first_line: int):
    lines = body.decode("ascii", "replace").splitlines()
    li = 0
    for name, count, props, _ in elements:
        if name == "vertex":
            _vertex_columns(props, {}, source)
        rows = []
        for k in range(count):
            while li < len(lines) and not lines[li].strip():
                li += 1
            if li >= len(lines):
                raise ParticleFileError(f"{source}: the file ends after {k} of {count} "
                                        f"'{name}' lines")
            words = lines[li].split()
            lineno = first_line + li + 1
            li += 1
            if name != "vertex":
                continue
            if len(words) != len(props):
                raise ParticleFileError(f"{source}: line {lineno} has {len(words)} values; the "
                                        f"header declares {len(props)} vertex properties "
                                        f"({' '.join(p[0] for p in props)})")
            try:
                rows.append([float(w) for w in words])
            except ValueError:
                bad = next(w for w in words if not _is_float(w))
                raise ParticleFileError(f"{source}: line {lineno}: '{bad}' is not a number") from None
        if name == "vertex":
            arr = np.array(rows, dtype=np.float64).reshape(count, len(props))
            cols = {p[0]: arr[:, j] for j, p in enumerate(props)}
            return _vertex_columns(props, cols, source)
    raise AssertionError("unreachable: vertex checked above")


def _is_float(w: str) -> bool:
    try:
        float(w)
        return True
    except ValueError:
        return False


def _ply_binary(body: bytes, elements, endian: str, source: str):
    off = 0
    for name, count, props, _ in elements:
        if any(len(p) == 3 for p in props):
            if name == "vertex":
                _vertex_columns(props, {}, source)
            off = _skip_lists(body, off, count, props, endian, name, source)
            continue
        dt = np.dtype([(f"f{j}", endian + p[1]) for j, p in enumerate(props)])
        need = dt.itemsize * count
        if off + need > len(body):
            have = max(0, (len(body) - off) // max(dt.itemsize, 1))
            raise ParticleFileError(f"{source}: the file is truncated: the '{name}' element needs "
                                    f"{need} bytes ({count} x {dt.itemsize}) but only "
                                    f"{len(body) - off} remain ({have} complete)")
        if name == "vertex":
            rec = np.frombuffer(body, dtype=dt, count=count, offset=off)
            cols = {p[0]: rec[f"f{j}"].astype(np.float64) for j, p in enumerate(props)}
            return _vertex_columns(props, cols, source)
        off += need
    raise AssertionError("unreachable: vertex checked above")


def _skip_lists(body, off, count, props, endian, name, source):
    """Steps over an element with list properties (faces before the vertices)."""
    for k in range(count):
        for p in props:
            if len(p) == 2:
                off += np.dtype(p[1]).itemsize
                continue
            ct, it = np.dtype(endian + p[1]), np.dtype(endian + p[2])
            if off + ct.itemsize > len(body):
                raise ParticleFileError(f"{source}: the file is truncated inside element "
                                        f"'{name}' ({k} of {count} read)")
            n = int(np.frombuffer(body, dtype=ct, count=1, offset=off)[0])
            off += ct.itemsize + n * it.itemsize
        if off > len(body):
            raise ParticleFileError(f"{source}: the file is truncated inside element '{name}' "
                                    f"({k} of {count} read)")
    return off


# ---- CSV ------------------------------------------------------------------------------------
def read_csv(text: str, source: str = "<csv>") -> dict:
    rows = [(i, r) for i, r in enumerate(csv.reader(io.StringIO(text)), start=1)
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ParticleFileError(f"{source}: empty: a CSV particle file needs a header row")
    _, header = rows[0]
    header = [h.strip() for h in header]
    if any(_is_float(h) for h in header):
        raise ParticleFileError(f"{source}: line {rows[0][0]}: the first row must name the "
                                f"columns (x, y, z, ...), found '{','.join(header)}'")
    dup = next((h for h in header if header.count(h) > 1), None)
    if dup is not None:
        raise ParticleFileError(f"{source}: line {rows[0][0]}: column '{dup}' appears twice")
    data = np.empty((len(rows) - 1, len(header)))
    for k, (line, r) in enumerate(rows[1:]):
        if len(r) != len(header):
            raise ParticleFileError(f"{source}: line {line} has {len(r)} values; the header has "
                                    f"{len(header)} columns")
        for j, c in enumerate(r):
            try:
                data[k, j] = float(c)
            except ValueError:
                raise ParticleFileError(f"{source}: line {line}, column '{header[j]}': "
                                        f"'{c.strip()}' is not a number") from None
    return _assemble({h: data[:, j] for j, h in enumerate(header)}, {}, source)


# ---- arrays (.npz and Python) ---------------------------------------------------------------
def read_npz(path, source: str = "<npz>") -> dict:
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except ValueError as e:
        raise ParticleFileError(f"{source}: cannot read the arrays ({e})") from None
    except (OSError, EOFError) as e:
        raise ParticleFileError(f"{source}: not a readable .npz file ({e})") from None
    return from_arrays(arrays, source)


def from_arrays(mapping, source: str = "<arrays>") -> dict:
    """{name: array} -> the table: `position` (N, 3) (or x, y, z columns), others (N,) or (N, 3)."""
    if not hasattr(mapping, "items"):
        raise ParticleFileError(f"{source}: expected a mapping of attribute names to arrays")
    vec: dict[str, np.ndarray] = {}
    cols: dict[str, np.ndarray] = {}
    n = None
    for k, v in mapping.items():
        if not isinstance(k, str):
            raise ParticleFileError(f"{source}: attribute names must be text, got {k!r}")
        a = np.asarray(v)
        if a.dtype.kind not in "biuf":
            raise ParticleFileError(f"{source}: attribute '{k}' has dtype {a.dtype}; expected numbers")
        if a.ndim == 1:
            m = a.shape[0]
        elif a.ndim == 2 and a.shape[1] == 3:
            m = a.shape[0]
        else:
            raise ParticleFileError(f"{source}: attribute '{k}' has shape {a.shape}; expected "
                                    "(N,) or (N, 3)")
        if n is None:
            n = m
        elif m != n:
            raise ParticleFileError(f"{source}: attribute '{k}' has {m} rows, others have {n}")
        if a.ndim == 2:
            vec[_VECTOR_ALIASES.get(k.lower(), _ident(k))] = a.astype(np.float64)
        else:
            cols[k] = a
    if "position" in vec:
        out = dict(vec)
        for k, a in cols.items():
            key = _SCALAR_ALIASES.get(k.lower(), _ident(k))
            out.setdefault(key, a.astype(np.float64))
        return _finish(out, n, source)
    if not cols:
        raise ParticleFileError(f"{source}: no position: expected an array 'position' of shape "
                                f"(N, 3) or columns x, y, z (found {', '.join(vec) or 'none'})")
    table = _assemble(cols, {}, source)
    for k, a in vec.items():
        table.setdefault(k, a)
    return table


def read_particles(path) -> dict:
    """The table of a .ply, .csv or .npz file, by its extension."""
    p = Path(path)
    source = str(path)
    ext = p.suffix.lower()
    if ext not in (".ply", ".csv", ".npz"):
        raise ParticleFileError(f"{source}: unknown particle file type '{p.suffix}' "
                                "(read .ply, .csv or .npz)")
    try:
        if ext == ".npz":
            if not p.is_file():
                raise FileNotFoundError(p)
            return read_npz(p, source)
        data = p.read_bytes()
    except OSError as e:
        raise ParticleFileError(f"cannot read {source}: {e.strerror or e}") from None
    if ext == ".ply":
        return read_ply(data, source)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ParticleFileError(f"{source}: not UTF-8 text") from None
    return read_csv(text, source)


def count_and_attributes(table: dict) -> tuple[int, list[tuple[str, str]]]:
    """(N, [(attribute, 'scalar' | 'vector')]) for listings."""
    n = len(table["position"])
    return n, [(k, "vector" if v.ndim == 2 else "scalar") for k, v in table.items()]

