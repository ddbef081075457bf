"""`vdslc export FILE.vol -o out.vdb [--field NAME ...]`: fields as OpenVDB grids
(vdsl/api/export.py; docs/interop.md)."""
from __future__ import annotations

import sys


def _box(text: str):
    import argparse
    try:
        v = [float(x) for x in text.replace("(", " ").replace(")", " ").replace(",", " ").split()]
    except ValueError:
        v = []
    if len(v) != 6:
        raise argparse.ArgumentTypeError(f"expected six numbers x0,y0,z0,x1,y1,z1, got {text!r}")
    return (tuple(v[:3]), tuple(v[3:]))


def cmd_export(args) -> int:
    from vdsl.api.export import export_vdb
    from vdsl.api.program import load
    from vdsl.cli.render import defines
    prog = load(args.file, **defines(args.define))
    names = export_vdb(prog, args.output, args.field or None, voxel=args.voxel, bounds=args.bounds,
                       compression=args.compression, half_width=args.half_width)
    print(f"wrote {args.output}: {', '.join(names)}", file=sys.stderr)
    return 0


def add_parser(sub, common):
    x = sub.add_parser("export", help="write fields as OpenVDB grids (.vdb)")
    common(x)
    x.add_argument("-o", "--output", required=True, help="the .vdb file to write")
    x.add_argument("--field", action="append", metavar="NAME",
                   help="a field to write (repeatable; default: the gridded fields and the "
                        "volumes' densities)")
    x.add_argument("--voxel", type=float, default=None,
                   help="voxel size of fields stamped for export (default 0.05; gridded "
                        "fields keep their grids unless --voxel or --bounds is given)")
    x.add_argument("--bounds", type=_box, default=None, metavar="X0,Y0,Z0,X1,Y1,Z1",
                   help="box of fields stamped for export (default: the volume's bounds, "
                        "else inferred)")
    x.add_argument("--compression", choices=["blosc", "zip", "none"], default="blosc",
                   help="leaf compression (default blosc, as Houdini writes)")
    x.add_argument("--half-width", type=float, default=3.0, dest="half_width",
                   help="level sets' narrow band in voxels (default 3)")
    x.set_defaults(fn=cmd_export)
