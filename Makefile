# The two commands of the README: `make render` and `make test`.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
EXAMPLE ?= examples/default.vol
NAME    := $(basename $(notdir $(EXAMPLE)))

.PHONY: render test venv gallery bench clean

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

clean:
	rm -rf out build dist *.egg-info
