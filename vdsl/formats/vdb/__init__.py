"""OpenVDB files (.vdb): a reader and a writer of the format OpenVDB's library defines.

    grids = read_vdb("smoke.vdb")              # list[VdbGrid], in file order
    g = read_vdb("smoke.vdb", grid="density")  # one grid by name (VdbFileError lists the names)
    write_vdb("out.vdb", [g], compression="blosc")

Implemented from the format as OpenVDB's source defines it (io/Archive, io/GridDescriptor,
io/Compression, tree/RootNode, InternalNode, LeafNode, math/Maps), not from its code:

  header    int64 magic 0x56444220, uint32 file version (222..225 read; 224 written, as
            OpenVDB 10), uint32 library major/minor, char has-grid-offsets, 36-char UUID,
            file metadata, int32 grid count
  grid      descriptor (unique name, type name + "_HalfFloat" when stored as half, instance
            parent), int64 grid/block/end positions; uint32 compression flags (none 0, zip 1,
            active mask 2, blosc 4); metadata; transform (map type name + map); topology
            (int32 buffer count 1; root: background, tile and child counts, tiles, children;
            internal nodes 32^3 then 16^3: child mask, value mask, compressed tile values,
            children; leaves 8^3: value mask); buffers (per leaf: mask, compressed values)
  values    "compressed values": one metadata byte saying which inactive values are implied
            (background, -background, one or two stored values, optionally a selection mask),
            then the active values only (active-mask compression) or all of them, each chunk
            raw, or as int64 size + zlib stream, or int64 size + Blosc chunk (negative size:
            stored raw); half floats when the type name ends in _HalfFloat

Supported: tree 5-4-3 grids of float, double, vec3s, vec3d (read; stored as float32),
FloatGrid and Vec3SGrid (write); the maps UniformScaleMap, ScaleMap, TranslationMap,
ScaleTranslateMap, UniformScaleTranslateMap and axis-aligned AffineMaps (others: a clear
error); instanced grids; metadata of the standard types. Every length and count is checked
against the bytes left, so a truncated or corrupt file raises VdbFileError, never crashes or
hangs. Pure file parsing (formats layer: core and model only, NumPy, zlib, blosc): `grid.py` (the
format's constants, VdbFileError, VdbGrid), `read.py`, `write.py`.
"""
from vdsl.formats.vdb.grid import (COMPRESS_ACTIVE_MASK, COMPRESS_BLOSC, COMPRESS_NONE, COMPRESS_ZIP,
                                   COMPRESSIONS, FOG, LEVEL_SET, VdbFileError, VdbGrid)
from vdsl.formats.vdb.read import form_kind, grid_names, read_vdb, read_vdb_header, resolve
from vdsl.formats.vdb.write import write_vdb

__all__ = ["VdbFileError", "VdbGrid", "read_vdb", "write_vdb", "grid_names", "read_vdb_header",
           "resolve", "form_kind", "COMPRESSIONS", "FOG", "LEVEL_SET", "COMPRESS_NONE",
           "COMPRESS_ZIP", "COMPRESS_ACTIVE_MASK", "COMPRESS_BLOSC"]
