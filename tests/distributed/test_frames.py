"""Frame lists, tile grids and output patterns; vdslc render's usage errors (exit 2)."""
import subprocess
import sys

import pytest

from vdsl.cli import main
from vdsl.rendering.sequence import (FrameSpecError, expand_pattern, output_paths, parse_frames,
                              parse_tiles, tile_rects)


@pytest.mark.parametrize("spec, frames", [
    ("5", [5]), ("1-4", [1, 2, 3, 4]), ("1-10:3", [1, 4, 7, 10]), ("0-0", [0]),
    ("1-3,7,10-20:5", [1, 2, 3, 7, 10, 15, 20]), (" 2 - 3 ", [2, 3]),
    ([3, 1, 2], [3, 1, 2]), (range(2), [0, 1])])
def test_parse_frames(spec, frames):
    assert parse_frames(spec) == frames


def test_parse_frames_240():
    assert parse_frames("1-240") == list(range(1, 241))


@pytest.mark.parametrize("spec, words", [
    ("", "empty"), ("abc", "bad frame range 'abc'"), ("5-1", "before the start"),
    ("1-10:0", "step must be >= 1"), ("-3", "bad frame range"), ("1.5", "bad frame range"),
    ("1-3,2", "frame 2 is listed twice"), ("1-", "bad frame range"), ("1,,2", "bad frame range")])
def test_parse_frames_errors(spec, words):
    with pytest.raises(FrameSpecError, match=words):
        parse_frames(spec)


def test_tiles_and_rects():
    assert parse_tiles("4") == (4, 1) and parse_tiles("2x3") == (2, 3) and parse_tiles(None) is None
    for bad in ("0", "2x0", "x", "2x3x4", "-1"):
        with pytest.raises(FrameSpecError):
            parse_tiles(bad)
    for w, h, r, c in [(23, 17, 3, 2), (5, 4, 8, 8), (1, 1, 1, 1)]:
        cover = [[0] * w for _ in range(h)]
        for y0, y1, x0, x1 in tile_rects(w, h, r, c):
            for y in range(y0, y1):
                for x in range(x0, x1):
                    cover[y][x] += 1
        assert all(v == 1 for row in cover for v in row)


def test_patterns(tmp_path):
    assert expand_pattern("out/cloud.####.exr", 7) == "out/cloud.0007.exr"
    assert expand_pattern("out/cloud.##.exr", 123) == "out/cloud.123.exr"
    assert expand_pattern("f.%04d.exr", 12) == "f.0012.exr"
    assert expand_pattern("f.%d.exr", 12) == "f.12.exr"
    assert expand_pattern("plain.exr", 3) == "plain.exr"
    assert output_paths("plain.exr", [3]) == {3: __import__("pathlib").Path("plain.exr")}
    with pytest.raises(FrameSpecError, match="no frame number"):
        output_paths("plain.exr", [1, 2])


def _run(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("frames, words", [
    ("abc", "bad frame range 'abc'"), ("9-2", "before the start"), ("1-4:0", "step"),
    ("", "empty frame list")])
def test_cli_bad_frames_exit_2(scene_file, tmp_path, capsys, frames, words):
    rc, err = _run(["render", str(scene_file), "--frames", frames, "-o",
                    str(tmp_path / "f.####.exr"), "--workers", "1"], capsys)
    assert rc == 2
    assert "usage error" in err and words in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("extra, words", [
    (["--frames", "1-2", "-o", "{d}/plain.exr"], "no frame number"),
    (["--frames", "1", "-D", "frame=2", "-o", "{d}/f.####.exr"], "not both"),
    (["--tiles", "3x", "-o", "{d}/f.exr"], "bad tiles"),
    (["--workers", "0", "-o", "{d}/f.exr"], "--workers must be >= 1")])
def test_cli_other_usage_errors(scene_file, tmp_path, capsys, extra, words):
    argv = ["render", str(scene_file)] + [a.format(d=tmp_path) for a in extra]
    rc, err = _run(argv, capsys)
    assert rc == 2, err
    assert words in err and "Traceback" not in err


def test_cli_script_error_exit_1(tmp_path, capsys):
    bad = tmp_path / "bad.vol"
    bad.write_text("scalar a = foo(1)\n")
    rc, err = _run(["render", str(bad), "--frames", "1-2", "-o", str(tmp_path / "f.####.exr"),
                    "--workers", "1"], capsys)
    assert rc == 1 and "bad.vol:1:12: error: unknown function 'foo'" in err


def test_cli_workers_1_uses_no_dask(scene_file, tmp_path):
    """--workers 1: a plain loop in this process; distributed is never imported."""
    code = ("import sys; from vdsl.cli import main; rc = main(sys.argv[1:]); "
            "print('DASK' if 'distributed' in sys.modules else 'NODASK'); sys.exit(rc)")
    out = subprocess.run([sys.executable, "-c", code, "render", str(scene_file), "--frames",
                          "2-3", "--workers", "1", "-o", str(tmp_path / "c.####.exr"), "--stats"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "NODASK"
    assert "2 frames" in out.stderr and "in-process" in out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.0002.exr", "c.0003.exr"]


def test_cli_sequence_on_local_cluster_with_tiles(scene_file, tmp_path, capsys):
    import numpy as np

    import vdsl
    from vdsl.formats.image import read_exr
    rc, err = _run(["render", str(scene_file), "--frames", "1-3:2", "--workers", "2", "--tiles",
                    "2x2", "-o", str(tmp_path / "w.####.exr"), "--stats", "-D", "speed=2",
                    "--backend", "c"], capsys)     # vdsl.render's backend (the CLI's default may differ)
    assert rc == 0, err
    assert "2 frames (4 tiles each) on 2 worker(s), local-cluster" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.0001.exr", "w.0003.exr"]
    ref = vdsl.render(vdsl.load(scene_file, frame=3, speed=2)).rgba
    assert np.array_equal(read_exr(tmp_path / "w.0003.exr").rgba, ref)
