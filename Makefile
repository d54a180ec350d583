# The two commands of the README, plus the ones developers use.
#   make demo   installs what is missing, builds, runs the main job on the simulated backend
#   make test   installs what is missing, builds, runs every test and the format check
#   make bench  builds and runs guidelock-bench (bench/rt-latency and dds-roundtrip: README)
#   make figures regenerates docs/figures/ and docs/results.md from the studies
#   make fuzz   the DSK bridge parser under libFuzzer (clang) for FUZZ_SECONDS (default 60)
JOBS ?= $(shell nproc)
BUILD ?= build
CMAKE_FLAGS ?=

.PHONY: all deps configure build test demo bench figures format format-check tidy asan fuzz clean

all: build

deps:
	@bash scripts/install-deps

# Configured once per build directory and CMAKE_FLAGS (kept in .guidelock-configure); after that
# `cmake --build` re-runs CMake by itself when a CMakeLists.txt changed, so a second `make demo`
# or `make test` on an unchanged tree goes straight to the (no-op) build.
configure: deps
	@if [ ! -f $(BUILD)/CMakeCache.txt ] || \
	    [ "$$(cat $(BUILD)/.guidelock-configure 2>/dev/null)" != "RelWithDebInfo $(CMAKE_FLAGS)" ]; then \
	  cmake -S . -B $(BUILD) --log-level=WARNING -DCMAKE_BUILD_TYPE=RelWithDebInfo $(CMAKE_FLAGS) >/dev/null && \
	  echo "RelWithDebInfo $(CMAKE_FLAGS)" > $(BUILD)/.guidelock-configure; \
	fi

build: configure
	@cmake --build $(BUILD) -j $(JOBS) -- --no-print-directory

# The tests' daemons write their snapshots to the temporary directory (no snapshot_dir given):
# one of the build's own, emptied before each run and removed after a run that passed.
test: build format-check
	@rm -rf $(BUILD)/test-tmp && mkdir -p $(BUILD)/test-tmp
	@cd $(BUILD) && TMPDIR=$(abspath $(BUILD))/test-tmp ctest --output-on-failure -j $(JOBS) --timeout 600
	@rm -rf $(BUILD)/test-tmp

demo: build
	@bash scripts/demo $(BUILD)

bench: build
	@$(BUILD)/bench/guidelock-bench --benchmark_min_time=0.2

figures: build
	@bash scripts/figures $(BUILD)

SOURCES = $(shell git ls-files '*.cpp' '*.hpp' '*.h' 2>/dev/null)

format:
	@clang-format -i $(SOURCES)

format-check: deps
	@clang-format --dry-run --Werror $(SOURCES) && echo "format-check: $(words $(SOURCES)) files clean"

tidy: configure
	@run-clang-tidy -quiet -p $(BUILD) $(addprefix $(CURDIR)/,$(filter %.cpp,$(SOURCES)))

asan: deps
	@cmake --preset asan >/dev/null && cmake --build --preset asan -j $(JOBS) && ctest --preset asan

FUZZ_SECONDS ?= 60
fuzz:
	@command -v clang++ >/dev/null || { echo "make fuzz needs clang++ (apt-get install clang)"; exit 1; }
	@mkdir -p $(BUILD)/fuzz/corpus
	@clang++ -std=c++20 -O1 -g -fsanitize=fuzzer,address,undefined -I. \
	  tests/fuzz/dsk_parser_fuzz.cpp rt/dsk/protocol.cpp -o $(BUILD)/fuzz/dsk_parser_fuzz
	@$(BUILD)/fuzz/dsk_parser_fuzz -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 $(BUILD)/fuzz/corpus

clean:
	@rm -rf build build-asan build-tsan
