# Two commands set everything up on a fresh machine: `make demo` and `make test`.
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

.PHONY: install install-extras bench-viewer demo test test-times data clean table1 table3 table4 bench bench-scale bench-bf16 real-scans fast-mode quality quality-preset time-to-result bench-kernels early-stop bench-memory movement-stop fewest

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

# Fit time with and without the live viewer (bench/viewer_overhead.json)
bench-viewer: install $(EXTRAS_STAMP)
	$(BIN)/python -m bench.viewer_overhead $(ARGS)

# Real scans without ground truth (angel, rabbit): real-scan preset, renders of input and output
real-scans: install
	$(BIN)/python -m experiments.real_scans $(ARGS)

bench: install
	$(BIN)/python -m bench.bench $(ARGS)

# Whole iterations with the compiled propagation kernel against torch's sparse product, interleaved
# (bench/kernels_20k.json; ARGS="--faces 250000 --preset real-scan --low-memory --threads 2 --out ...")
bench-kernels: install
	$(BIN)/python -m bench.kernels $(ARGS)

# The low-memory mode's allocator and glibc settings: user/system time, page faults, peak RSS of fresh
# processes (bench/alloc_cache_250k.json; ARGS="--faces 1000000 --iters 1 --out ..." for 1M, about 20 min)
bench-memory: install
	$(BIN)/python -m bench.huge_pages --only huge --malloc cache prompt --out bench/alloc_cache_250k.json $(ARGS)

# How load, set-up, s/iteration, peak RSS and evaluation grow from 50k to 1M faces (bench/scale.json, .md);
# the 1M size needs about an hour and most of 24 GB here. ARGS="--faces 50000 100000" for a part of it.
bench-scale: install
	$(BIN)/python -m bench.scale $(ARGS)

# bf16 against fp32 on fandisk and block, cad-fast and cad (bench/bf16/bf16.md; about 1.5 h on one core here)
bench-bf16: install
	$(BIN)/python -m experiments.bf16 $(ARGS)

# Time to result: cad-fast / non-cad-fast against the Table 1 reference runs (bench/fast_mode/fast_mode.md)
fast-mode: install
	$(BIN)/python -m experiments.fast_mode $(ARGS)

# Choosing the quality preset (experiments/results/quality/quality.md): STAGE=select fits every candidate on
# sharp-sphere and twelve; STAGE=confirm ARGS="--candidates NAME --seeds 0 1" the chosen one on every row with data
STAGE ?= select
quality: install
	$(BIN)/python -m experiments.quality $(STAGE) $(ARGS)

# The quality preset's column of tables 1, 3 and 4 (cad-hq / non-cad-hq, seeds 0 and 1 on every row with data;
# about 4 h on one core for the small meshes, 2-2.5 h per seed for each of nicolo, carter and grayloc).
# ARGS="--mesh fandisk" for one mesh; finished fits are reused.
quality-preset: install
	$(BIN)/python -m experiments.quality confirm --seeds 0 1 $(ARGS)
	for t in 1 3 4; do $(BIN)/python -m experiments.run --table $$t --collect-only || exit 1; done

# Time to result on fandisk and block: paper preset, fast preset, quality preset (cad-hq) and cad-hq-short,
# one run (experiments/results/time_to_result/time_to_result.md; about 2 h on one core here, plus 20-30 min
# per cad-hq-short fit);
# ARGS="--only short" fits only that one and keeps the other rows.
time-to-result: install
	$(BIN)/python -m experiments.time_to_result $(ARGS)

# Where the finished fits first reach the paper's AAD, and the early stop replayed over their curves
# (experiments/results/time_to_result/first_reach.md, early_stop.md; seconds, nothing is fitted)
early-stop: install
	$(BIN)/python -m experiments.first_reach
	$(BIN)/python -m experiments.early_stop

# The output-movement early stop: the quality preset fitted again with the output's movement recorded, then
# the rule replayed (experiments/results/time_to_result/movement_stop.md; 0.5-2 h per mesh on one core here;
# finished fits are reused, a stopped one continues). STAGE=collect only replays.
movement-stop: install
	$(BIN)/python -m experiments.movement_stop $(if $(filter collect,$(STAGE)),collect,fit) $(ARGS)

# The shortest CAD fit that still reaches the paper (experiments/results/fewest/fewest.md): the candidates
# of experiments/rows.py FEWEST (fewer iterations, other rates, warm-up, half-width networks) on twelve, then
# sharp-sphere where twelve met the paper; 4-45 min per fit on one core here; STAGE=confirm the chosen one
# (rows.FEWEST_PRESET, shipped as cad-hq-short) on Table 1's CAD rows, STAGE=collect the table only.
fewest: install
	$(BIN)/python -m experiments.fewest $(if $(filter confirm collect,$(STAGE)),$(STAGE),select) $(ARGS)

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
