# The two commands of the README: `make render` and `make test`.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
EXAMPLE ?= examples/default.vol
NAME    := $(basename $(notdir $(EXAMPLE)))

.PHONY: render test venv gallery bench peers clean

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
TEST_JOBS ?= auto
test: $(STAMP)
	$(VPY) -m pytest tests -n $(TEST_JOBS) --dist loadgroup

# The figures of the seed as examples/fig_*.vol -> docs/images/gallery/*.png + docs/gallery.md.
# matplotlib (the `plots` extra, installed with the venv) draws the phase plots.
gallery: $(STAMP)
	$(VPY) benchmarks/gallery.py

bench: $(STAMP)
	$(VENV)/bin/vdslc bench fields -o out/bench

# Peer programs the benchmarks compare against (benchmarks/peers/): OpenVDB from Debian
# (libopenvdb-dev; its headers need boost), installed with apt-get when missing (as root, or
# through sudo where there is one), then built into out/peers/.
PEER_PKGS := libopenvdb-dev libboost-dev libtbb-dev g++
peers:
	@if [ ! -f /usr/include/openvdb/openvdb.h ] || [ ! -d /usr/include/boost/numeric ]; then \
	  SUDO=$$(command -v sudo >/dev/null 2>&1 && [ "$$(id -u)" != 0 ] && echo sudo); \
	  $$SUDO apt-get update && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y \
	    --no-install-recommends $(PEER_PKGS); fi
	mkdir -p out/peers
	g++ -O3 -std=c++17 -march=native benchmarks/peers/vdb_particles.cpp \
	  -o out/peers/vdb_particles -lopenvdb -ltbb -lImath -lpthread

clean:
	rm -rf out build dist *.egg-info
