# batchrl: every target sets MuJoCo up first (`make setup`, idempotent and fast when done).
CARGO ?= cargo
BATCHRL := target/release/batchrl

.PHONY: setup build test run bench lint fmt clean

## setup: download the PyPI wheel mujoco==3.17.0, check it, extract libmujoco into .mujoco/lib
setup:
	@scripts/setup-mujoco.sh

## build: the release binary target/release/batchrl
build: setup
	$(CARGO) build --release --locked -p runner

## test: every unit, integration and end-to-end test (optimised build)
test: build
	$(CARGO) test --release --locked --workspace

## run: the quickstart
run: build
	@mkdir -p results/quickstart
	$(BATCHRL) env list
	$(BATCHRL) env rollout --env Hopper-v1 --seed 0 --steps 1000 --policy random --out results/quickstart/hopper-random.csv
	@echo "quickstart: one Hopper-v1 episode under a random policy is in results/quickstart/hopper-random.csv"

## bench: throughput tables (env steps/s against raw MuJoCo; network GFLOP/s against the sgemm peak)
bench: build
	$(BATCHRL) bench env
	$(BATCHRL) bench nn

## lint: formatting and clippy, as CI would want them
lint: setup
	$(CARGO) fmt --all -- --check
	$(CARGO) clippy --release --locked --workspace --all-targets -- -D warnings

fmt:
	$(CARGO) fmt --all

clean:
	$(CARGO) clean
