# Thin wrapper over the CMake presets. Every target sets up first (a no-op
# when the packages are installed), so one command works on a fresh
# Debian 12 machine.
PRESET ?= release
BUILD  := build/$(PRESET)
JOBS   ?= $(shell nproc)

.PHONY: all setup configure build test test-load test-asan fuzz bench run demo clean

all: build

setup:
	@bash tools/setup.sh

configure: setup
	@cmake --preset $(PRESET) > /dev/null

build: configure
	@cmake --build $(BUILD) -j $(JOBS)

# Every test: unit, integration, system and slow labels, but not the
# cluster load test (label load: it measures the machine and must run alone;
# `make test-load`); then (release only) the libFuzzer targets in their own
# clang build, 20 s each (make fuzz).
test: build
	@ctest --test-dir $(BUILD) -j $(JOBS) -LE '^load$$' --output-on-failure --timeout 900
	@if [ "$(PRESET)" = release ]; then $(MAKE) --no-print-directory fuzz; fi

# The 8-env-sim cluster load test, alone (docs/RELIABILITY.md).
test-load: build
	@ctest --test-dir $(BUILD) -L '^load$$' -V --timeout 900

# The same suite under AddressSanitizer + UndefinedBehaviorSanitizer.
test-asan:
	@$(MAKE) --no-print-directory test PRESET=asan

bench: build
	@$(BUILD)/bench/cosafe-bench --benchmark_counters_tabular=true $(BENCH_ARGS)

# The main job: the quickstart experiment through every service in one
# process (results in runs/cosafe.db, report in runs/<run_id>/report).
run: build
	@$(BUILD)/clients/cli/cosafe run examples/quickstart.yaml $(RUN_ARGS)

# A multi-agent world simulation with its summary.
demo: build
	@$(BUILD)/apps/cosafe-demo $(DEMO_ARGS)

clean:
	@rm -rf build

# The distributed loop's step latency next to ddsperf, both DDS vendors,
# in a loopback-only network namespace (docs/BENCHMARKS.md).
.PHONY: bench-loop
bench-loop: build
	@for t in fastdds cyclonedds; do \
	  tools/netns-run $(BUILD)/bench/loop/cosafe-loop-bench --transport $$t $(LOOP_BENCH_ARGS) || exit 1; \
	done

# libFuzzer targets of tests/fuzz (experiment files, checkpoints, both DDS
# vendors' received samples) under ASan + UBSan, FUZZ_TIME seconds each:
# the fuzz preset (clang), building only the fuzzers and what they link.
FUZZ_TIME ?= 20
.PHONY: fuzz
fuzz: setup
	@cmake --preset fuzz -DCOSAFE_FUZZ_TIME=$(FUZZ_TIME) > /dev/null
	@cmake --build build/fuzz -j $(JOBS) --target cosafe_fuzzers
	@ctest --test-dir build/fuzz -L '^fuzz$$' -j $(JOBS) --output-on-failure --timeout 900
