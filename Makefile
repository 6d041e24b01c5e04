# Two commands set everything up on a fresh machine: `make demo` and `make test`.
# The studies (studies/<name>/) run by `python -m studies.<name>`, as each one's README says.
PYTHON     ?= python3
VENV       ?= .venv
# CPU wheel by default; for CUDA e.g. make install TORCH_SPEC="torch==2.13.0" TORCH_INDEX=<a CUDA wheel index URL>
TORCH_SPEC ?= torch==2.13.0
TORCH_INDEX ?=
DATA_URL   ?= https://github.com/astaka-pe/Dual-DMP/raw/main/datasets.zip
BIN        := $(VENV)/bin
STAMP      := $(VENV)/.ddmp-installed
# OpenMP threads spin while waiting; on a shared 2-core machine that starves the neighbour
export OMP_WAIT_POLICY ?= PASSIVE

.PHONY: install install-extras bench-viewer bench-per-100k demo test test-times data clean table1 table3 table4 bench bench-scale real-scans bench-kernels bench-memory

install: $(STAMP)

$(STAMP): setup.cfg pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet "$(TORCH_SPEC)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX))
	$(BIN)/python -m pip install --quiet -e ".[test]"
	touch $@

demo: install
	$(BIN)/ddmp demo -o demo_out

# The tests also cover the optional extras (viewer, Ray), so they are installed here, not for the demo.
EXTRAS_STAMP := $(VENV)/.ddmp-extras-installed
$(EXTRAS_STAMP): $(STAMP)
	$(BIN)/python -m pip install --quiet -e ".[test,viewer,ray]"
	touch $@

install-extras: $(EXTRAS_STAMP)

test: install $(EXTRAS_STAMP)
	$(BIN)/ruff check .
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q

# The suite with each test's CPU seconds (which holds on a busy machine, unlike wall time), largest first
test-times: install $(EXTRAS_STAMP)
	OMP_NUM_THREADS=1 $(BIN)/python -m pytest -q --cpu-times test_cpu_times.txt
	head -20 test_cpu_times.txt

# Reproduce the paper's tables (CPU: hours at 1000 iterations; pass ARGS="--iters 50" for a quick pass,
# ARGS="--device cuda" on a GPU). Finished runs are reused; results land in experiments/results/.
# RAY=1 runs the rows as Ray tasks (a local instance, or RAY_ADDRESS's cluster; ARGS="--gpus-per-run 0.5").
ARGS ?=
RAY ?=
table1 table3 table4: install $(if $(RAY),$(EXTRAS_STAMP))
	$(BIN)/python -m experiments.run --table $(subst table,,$@) --figures $(if $(RAY),--ray) $(ARGS)

# Fit time with and without the live viewer (bench/results/viewer_overhead.json)
bench-viewer: install $(EXTRAS_STAMP)
	$(BIN)/python -m bench.viewer_overhead $(ARGS)

# Real scans without ground truth (angel, rabbit): real-scan preset, renders of input and output
real-scans: install
	$(BIN)/python -m experiments.real_scans $(ARGS)

bench: install
	$(BIN)/python -m bench.bench $(ARGS)

# Seconds per iteration per 100k faces as a user measures them, 1 and 2 threads (bench/results/per_100k.json, .md)
bench-per-100k: install
	$(BIN)/python -m bench.per_100k $(ARGS)

# Whole iterations with the compiled propagation kernel against torch's sparse product, interleaved
# (bench/results/kernels_20k.json; ARGS="--faces 250000 --preset real-scan --low-memory --threads 2 --out ...")
bench-kernels: install
	$(BIN)/python -m bench.kernels $(ARGS)

# The low-memory mode's allocator and glibc settings: user/system time, page faults, peak RSS of fresh
# processes (bench/results/alloc_cache_250k.json; ARGS="--faces 1000000 --iters 1 --out ..." for 1M, about 20 min)
bench-memory: install
	$(BIN)/python -m bench.huge_pages --only huge --malloc cache prompt --out bench/results/alloc_cache_250k.json $(ARGS)

# How load, set-up, s/iteration, peak RSS and evaluation grow from 50k to 1M faces (bench/results/scale.json, .md);
# the 1M size needs about an hour and most of 24 GB here. ARGS="--faces 50000 100000" for a part of it.
bench-scale: install
	$(BIN)/python -m bench.scale $(ARGS)

# The official meshes (astaka-pe/Dual-DMP); needs the internet. Nothing partial is left behind.
data:
	mkdir -p data
	curl -fL --retry 2 -o data/.datasets.zip.part "$(DATA_URL)" || { rm -f data/.datasets.zip.part; \
	  echo "make data: could not download $(DATA_URL); put the meshes under data/ or set DDMP_DATA" >&2; exit 1; }
	mv data/.datasets.zip.part data/datasets.zip
	$(BIN)/python -c "import zipfile; zipfile.ZipFile('data/datasets.zip').extractall('data')"
	rm data/datasets.zip

clean:
	rm -rf $(VENV) demo_out ddmp_out .pytest_cache *.egg-info
