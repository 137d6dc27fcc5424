# Two commands do all the set-up:  `make demo` (sub-goals of grid-3 on the CPU) and `make test`.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
BASE    := $(VENV)/.installed-base
OUT     ?= runs/demo

.PHONY: demo test test-fast lint bench docs notebook clean-venv

# The base install: what the tabular jobs need (warp-lang, NumPy, gymnasium, tyro, ...); `make demo`
# needs no more.
$(BASE): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/pip install -q -e .
	touch $(BASE)

# Everything the tests exercise: every extra (torch, mujoco-warp, Ray, SB3, ...).
$(STAMP): $(BASE)
	# Without an NVIDIA driver, take the CPU build of torch (a local wheel here, not a CUDA download).
	if command -v nvidia-smi >/dev/null 2>&1; then $(BIN)/pip install -q torch; else $(BIN)/pip install -q torch==2.13.0; fi
	$(BIN)/pip install -q -e '.[fetch,sweep,tensorboard,wandb,test,lint,minigrid,sb3]'
	touch $(STAMP)

demo: $(BASE)
	$(BIN)/warp-sro subgoals --env grid-3 --device cpu --out $(OUT) --force

# The tests spread over the machine's cores (pytest-xdist; worksteal keeps both busy to the end:
# most tests run one single-threaded process, the slowest wait on subprocesses and Ray).
test: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist worksteal tests

# Every test not marked slow (about 1.5 minutes on 2 cores).
test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -n auto --dist worksteal -m "not slow" tests

lint: $(STAMP)
	$(BIN)/python -m ruff check warp_sro kernels tests tools

bench: $(STAMP)
	$(BIN)/python tools/bench.py --out runs/bench

# The docs extra (mkdocs-material, mkdocstrings, nbclient), on top of the set-up above.
DOCS_STAMP := $(VENV)/.installed-docs
$(DOCS_STAMP): $(STAMP) pyproject.toml
	$(BIN)/pip install -q -e '.[docs]'
	touch $(DOCS_STAMP)

# The docs site in site/: a broken link, a missing anchor or an undocumented public member of an
# API page fails the build (--strict). The command-line reference is generated from the jobs' --help.
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# The notebooks under examples/: committed without outputs (checked), then executed in a temporary folder.
notebook: $(DOCS_STAMP)
	$(BIN)/python tools/run_notebooks.py

clean-venv:
	rm -rf $(VENV)
