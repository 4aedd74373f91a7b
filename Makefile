# batchrl: every target sets MuJoCo up first (`make setup`, idempotent and fast when done).
CARGO ?= cargo
BATCHRL := target/release/batchrl
SCALE ?= quick
JOBS ?=
JOBS_FLAG := $(if $(JOBS),--jobs $(JOBS),)

.PHONY: setup python build test test-next-path test-avx512-emulated run bench lint fmt clean fig1 fig2 fig4 fig5 fig6 modern toy figures reference slurm-check

## setup: download the PyPI wheel mujoco==3.17.0, check it, extract libmujoco into .mujoco/lib
setup:
	@scripts/setup-mujoco.sh

## python: the tests' Python packages (tests/requirements.txt, pinned) in .venv/ (idempotent, offline when done)
python: setup
	@scripts/setup-python.sh

## build: the release binary target/release/batchrl
build: setup
	$(CARGO) build --release --locked -p runner

## test: every unit, integration and end-to-end test (optimised build); the
## tests that read logs with the Python packages get .venv's interpreter
test: build python
	BATCHRL_PYTHON=$(CURDIR)/.venv/bin/python $(CARGO) test --release --locked --workspace

## test-next-path: the nn and agents tests on the next f32 kernel path below the one this CPU picks
test-next-path: build
	@next=$$(if grep -qw avx512f /proc/cpuinfo; then echo avx2; else echo portable; fi); \
	echo "nn and agents tests with BATCHRL_KERNELS=$$next"; \
	BATCHRL_KERNELS=$$next $(CARGO) test --release --locked -p nn -p agents

## test-avx512-emulated: the nn and agents tests (fingerprints, nn, determinism; TESTS="..." picks others, e2e ones such as same_numbers too) on the avx512 path of a Skylake-X emulated by Bochs, for CPUs without AVX-512 (about an hour; apt-get as root)
test-avx512-emulated: setup
	scripts/avx512-emulated.sh $(TESTS)

## run: the quickstart: BCQ vs DDPG on a random Pendulum batch, with a figure and a summary
run: build
	$(BATCHRL) run experiments/quickstart.toml $(JOBS_FLAG)

## fig1 ... fig6, modern: run a figure's spec (modern: the post-2019 baselines) at SCALE (smoke, quick or paper; default quick) and draw it
fig1 fig2 fig4 fig5 fig6 modern: build
	$(BATCHRL) run experiments/$@.toml --scale $(SCALE) $(JOBS_FLAG)

## toy: the tabular experiments (Figure 3 MDP, Theorem 4) at SCALE, printed and saved to results/toy/SCALE/report.txt
toy: build
	@mkdir -p results/toy
	$(BATCHRL) toy --spec experiments/toy.toml --scale $(SCALE) --out results/toy/$(SCALE)/report.txt

figures: fig1 fig2 fig4 fig5 fig6 toy

## reference: REPRODUCTION.md's runs (toy, fig2, fig5, fig4, fig6 at SCALE; SPECS=fig1 SCALE=medium for claim 2b), copied to results/reference/
reference: build
	SCALE=$(SCALE) JOBS=$(JOBS) scripts/reference.sh

## slurm-check: a one-node Slurm cluster on this machine runs a smoke sweep from `batchrl plan --slurm`, then stops two array tasks mid-run (scancel), resubmits and checks the numbers
slurm-check: build
	scripts/slurm-check.sh

## bench: throughput tables (env steps/s against raw MuJoCo; GFLOP/s against the sgemm peak; agent iterations/s)
bench: build
	$(BATCHRL) bench env
	$(BATCHRL) bench nn
	$(BATCHRL) bench agent

## lint: formatting and clippy
lint: setup
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --workspace --all-targets -- -D warnings

fmt:
	$(CARGO) fmt --all

clean:
	$(CARGO) clean
