# The two commands of the README: `make render` and `make test`.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
EXAMPLE ?= examples/default.vol
NAME    := $(basename $(notdir $(EXAMPLE)))

.PHONY: render test test-peers venv gallery bench peers interop clean

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[dev,plots]'
	touch $(STAMP)

venv: $(STAMP)

render: $(STAMP)
	mkdir -p out
	$(VENV)/bin/vdslc render $(EXAMPLE) -o out/$(NAME).exr --preview out/$(NAME).png
	@echo "wrote out/$(NAME).exr and out/$(NAME).png"

# One pytest worker per CPU (pytest-xdist); modules that share an expensive module or session
# fixture carry pytest.mark.xdist_group, so `loadgroup` keeps each on one worker.
# The VDB tests read and write files with the peer, OpenVDB (Debian's python3-openvdb for the
# system python3, and vdb_print): installed here when missing (as root, or through sudo where
# there is one); where that cannot be done, those tests skip and say why.
TEST_JOBS ?= auto
TEST_PKGS := python3-openvdb libopenvdb-tools
test: $(STAMP) test-peers
	$(VPY) -m pytest tests -n $(TEST_JOBS) --dist loadgroup

test-peers:
	@if ! command -v vdb_print >/dev/null || ! /usr/bin/python3 -c "import pyopenvdb" 2>/dev/null; then \
	  SUDO=$$(command -v sudo >/dev/null 2>&1 && [ "$$(id -u)" != 0 ] && echo sudo); \
	  ( $$SUDO apt-get update -q && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -q \
	    --no-install-recommends $(TEST_PKGS) ) >/dev/null 2>&1 \
	  || echo "note: could not install $(TEST_PKGS); the OpenVDB cross-checks will skip"; fi

# The figures of the seed as examples/fig_*.vol -> docs/images/gallery/*.png + docs/gallery.md.
# matplotlib (the `plots` extra, installed with the venv) draws the phase plots.
gallery: $(STAMP)
	$(VPY) benchmarks/gallery.py

bench: $(STAMP)
	$(VENV)/bin/vdslc bench fields -o out/bench

# Peer programs the benchmarks compare against (benchmarks/peers/): OpenVDB from Debian
# (libopenvdb-dev; its headers need boost), installed with apt-get when missing (as root, or
# through sudo where there is one), then built into out/peers/.
PEER_PKGS := libopenvdb-dev libopenvdb-tools python3-openvdb libboost-dev libtbb-dev g++
peers:
	@if [ ! -f /usr/include/openvdb/openvdb.h ] || [ ! -d /usr/include/boost/numeric ] || ! command -v vdb_print >/dev/null; then \
	  SUDO=$$(command -v sudo >/dev/null 2>&1 && [ "$$(id -u)" != 0 ] && echo sudo); \
	  $$SUDO apt-get update && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y \
	    --no-install-recommends $(PEER_PKGS); fi
	mkdir -p out/peers
	g++ -O3 -std=c++17 -march=native benchmarks/peers/vdb_particles.cpp \
	  -o out/peers/vdb_particles -lopenvdb -ltbb -lImath -lpthread

# Blender as a Python module (the `bpy` package, ~1 GB, in its own venv; outside `make test`)
# renders the exported default example with Cycles beside vdsl's image: docs/interop.md.
BPY_VENV    := out/interop/venv
BPY_VERSION ?= 5.0.1
interop: $(STAMP)
	test -x $(BPY_VENV)/bin/python || $(PY) -m venv $(BPY_VENV)
	$(BPY_VENV)/bin/python -c "import bpy" 2>/dev/null || $(BPY_VENV)/bin/pip install -q bpy==$(BPY_VERSION)
	$(VPY) benchmarks/interop/blender_compare.py --blender-python $(BPY_VENV)/bin/python

clean:
	rm -rf out build dist *.egg-info
