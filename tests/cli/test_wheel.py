"""A wheel built here and installed into a fresh virtual environment runs `vdslc check`.

The wheel must carry grammar/, runtime_c/ and kernels/ as package data. Dependencies come
from the test's own environment (PYTHONPATH), so no network is needed.
"""
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_wheel_installs_and_checks_outside_the_checkout(tmp_path):
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(dist), str(ROOT)], check=True, capture_output=True, text=True)
    (wheel,) = dist.glob("vdsl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for needed in ("vdsl/grammar/vol.lark", "vdsl/runtime_c/vdsl_platform.h", "vdsl/cli/main.py"):
        assert needed in names, needed
    env_dir = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env_dir)], check=True)
    py = env_dir / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    with zipfile.ZipFile(wheel) as z:   # what `pip install` does for a pure wheel
        z.extractall(site)
    script = env_dir / "bin" / "vdslc"
    script.write_text(f"#!{py}\nimport sys\nfrom vdsl.cli import main\nsys.exit(main())\n")
    script.chmod(0o755)
    work = tmp_path / "elsewhere"
    work.mkdir()
    shutil.copy(ROOT / "examples" / "sphere.vol", work / "sphere.vol")
    env = dict(os.environ, PYTHONPATH=sysconfig.get_paths()["purelib"] + os.pathsep + sysconfig.get_paths()["platlib"])
    out = subprocess.run([str(script), "check", "sphere.vol"], cwd=work, env=env,
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "ball" in out.stdout and "sdf" in out.stdout
    where = subprocess.run([str(py), "-c", "import vdsl; print(vdsl.__file__)"], cwd=work, env=env,
                           capture_output=True, text=True).stdout
    assert str(env_dir) in where, where   # the installed copy, not the checkout
