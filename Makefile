# Two commands for a fresh machine:  `make run`  (set up, then the main job)  and  `make test-all`  (what CI runs; `make test`: the everyday loop).
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin
SCENE  ?= spheres
OUT    ?= out/$(SCENE)

.PHONY: methods-report layers-report setup run test test-all test-isa mutants report llvm clean docs teaser

setup: $(VENV)/.installed

# libLLVM >= 16 for Dr.Jit's LLVM backend (Debian's 15 aborts inside Dr.Jit, 14 is refused):
# any installed one (or $DRJIT_LIBLLVM_PATH) is enough; apt-get runs only when there is none
LLVM_GLOBS = /usr/lib/*/libLLVM-1[6-9]*.so* /usr/lib/*/libLLVM-[2-9][0-9]*.so* \
             /usr/lib/*/libLLVM.so.1[6-9]* /usr/lib/*/libLLVM.so.[2-9][0-9]* \
             /usr/lib/llvm-1[6-9]/lib/libLLVM*.so* /usr/lib/llvm-[2-9][0-9]/lib/libLLVM*.so*
llvm:
	@found=; for f in $$DRJIT_LIBLLVM_PATH $(LLVM_GLOBS); do [ -e "$$f" ] && found=$$f && break; done; \
	if [ -n "$$found" ]; then \
	  echo "libLLVM >= 16 found: $$found"; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19; \
	else \
	  echo "Dr.Jit needs libLLVM >= 16: run 'sudo apt-get install -y libllvm19' (or set DRJIT_LIBLLVM_PATH)"; exit 1; \
	fi

$(VENV)/.installed: pyproject.toml | llvm
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $@

run: setup
	$(BIN)/ssct run $(SCENE) -o $(OUT)

# the generated parts of README.md and docs/ (answer tables, CLI and sweep-key references, bench
# figures), from the committed reports and bench results; tests/test_docs.py checks them
docs: setup
	$(BIN)/ssct docs

# README's picture: corridor at alpha 0.1 through `ssct run`, then its panels side by side
teaser: setup
	$(BIN)/ssct run corridor --roughness 0.1 -o out/teaser
	$(BIN)/ssct docs --teaser out/teaser

# pytest-xdist: one worker per core, a test file's tests in one worker (its module fixtures once)
XDIST ?= -n auto --dist loadfile
test: setup
	$(BIN)/python -m pytest -q $(XDIST)

test-all: setup
	$(BIN)/python -m pytest -q -m '' $(XDIST)

# the default tests once per LLVM target this CPU runs ($SSCT_LLVM_TARGET: instruction set and
# vector width, ssct_drjit/base/llvm_target.py), so a tolerance too tight for another CPU fails here;
# each target is probed first in a fresh process (`python -m ssct_drjit.base.llvm_target`), and one
# whose kernels fail to compile or abort LLVM is skipped with its one-line reason;
# TARGETS="avx2 sse42-fma" picks some, PYTEST_ARGS="-m ''" runs the slow tests too
TARGETS ?=
PYTEST_ARGS ?=
test-isa: setup
	@set -e; targets="$(TARGETS)"; \
	targets="$$($(BIN)/python -m ssct_drjit.base.llvm_target $$targets)"; \
	[ -n "$$targets" ] || { echo "test-isa: no LLVM target runs here"; exit 1; }; \
	for t in $$targets; do echo "== SSCT_LLVM_TARGET=$$t"; \
	  SSCT_LLVM_TARGET=$$t $(BIN)/python -m pytest -q $(XDIST) $(PYTEST_ARGS); done

# what the CI checks catch (bench/results/mutants.md): each mutant of the tracer against the golden
# and threshold checks; MUTANTS_ARGS= (empty) also runs the rest of the default tests per mutant
MUTANTS_ARGS ?= --quick
mutants: setup
	$(BIN)/python bench/mutants.py $(MUTANTS_ARGS) -o bench/results

# the committed filters report: the headline sweep (hours on 2 cores; resumable; WORKERS=N runs it
# on N local Dask workers), then reports/filters/{index.html,plots/,README.md,results.parquet}
# (and results.csv, 7 MB, not committed)
WORKERS ?=
report: setup
	$(BIN)/ssct sweep bench/configs/filters.toml -o results/filters $(if $(WORKERS),--workers $(WORKERS))
	$(BIN)/ssct report results/filters -o reports/filters

# the committed methods report (issue 14): SSCT with and without the probe fallback against
# stochastic SSR, then reports/methods; the Pareto plots against Mitsuba's Monte Carlo after it
methods-report: setup
	$(BIN)/ssct sweep bench/configs/methods.toml -o results/methods $(if $(WORKERS),--workers $(WORKERS))
	$(BIN)/ssct report results/methods -o reports/methods
	$(BIN)/python bench/run_time_vs_error.py --config bench/configs/methods.toml -o bench/results/methods

# the committed layers report (issue 16): 1 and 2 depth layers x plain and edge-aware depth, on
# every built-in scene with on-screen reflections, then reports/layers; the 512x384 frame times after it
layers-report: setup
	$(BIN)/ssct sweep bench/configs/layers.toml -o results/layers $(if $(WORKERS),--workers $(WORKERS))
	$(BIN)/ssct report results/layers -o reports/layers
	$(BIN)/python bench/layers_time.py -o bench/results/layers

clean:
	rm -rf $(VENV) out .pytest_cache
