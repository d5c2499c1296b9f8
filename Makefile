# occufit: `make run` runs the main job on the shipped data, `make test` runs every test.
CARGO ?= cargo
BIN := target/release/occufit
DATASET ?= volunteer_data/seriesA-braking12-mismatched

.PHONY: build run fit compare test lint bench clean

build:
	$(CARGO) build --release

FITS := fits/$(notdir $(DATASET))

# The main job: let the data choose the body (forward selection over the mechanisms, see
# docs/compare.md), then classify the occupants, build the corridors, make the default gain sets
# and the report, all of the chosen structure. (The base model alone: `make fit`.)
# A combined (braking and steering) series: the comparison of its structures (planes apart, the
# 2.5D body with the planar or the coupled controller, then the 2.5D mechanisms; docs/combined.md),
# then the 2.5D population steps of the chosen structure: types by the torso excursion along the
# resultant load, corridors of the four channels, 2.5D default sets, the report with both planes.
COMBINED := $(shell grep -qs '"maneuver": *"combined"' $(DATASET)/dataset.json && echo yes)

run: build
ifeq ($(COMBINED),yes)
	$(BIN) check $(DATASET)
	$(BIN) compare $(DATASET) --out $(FITS)/compare
	@# The chosen 2.5D structure; when the comparison chose a planes-apart fit (bare or with
	@# mechanisms), the planar population steps on its fits (one plane at a time).
	@if grep -qs '"chosen": *"planes-apart' $(FITS)/compare/compare.json; then \
	  chosen=$$(sed -n 's/^ *"chosen": *"\([^"]*\)".*/\1/p' $(FITS)/compare/compare.json); \
	  src="--fits $(FITS)/compare/$$chosen"; what="the $$chosen fits, per plane"; \
	else src="--compare $(FITS)/compare"; what="the chosen 2.5D structure, both planes"; fi; \
	set -x; \
	$(BIN) types $(DATASET) $$src && \
	$(BIN) corridor $(DATASET) --out $(FITS)/corridors.csv && \
	$(BIN) defaults $(DATASET) $$src --out $(FITS)/defaults.json && \
	$(BIN) report $(DATASET) $$src --defaults $(FITS)/defaults.json --out $(FITS)/report.html && \
	{ set +x; } 2>/dev/null && \
	echo "report ($$what): $(FITS)/report.html (numbers in $(FITS)/report.json, structures in $(FITS)/compare/compare.json)"
else
	$(BIN) check $(DATASET)
	$(BIN) compare $(DATASET) --out $(FITS)/compare
	$(BIN) types $(DATASET) --compare $(FITS)/compare
	$(BIN) corridor $(DATASET) --out $(FITS)/corridors.csv
	$(BIN) defaults $(DATASET) --compare $(FITS)/compare --out $(FITS)/defaults.json
	$(BIN) report $(DATASET) --compare $(FITS)/compare --defaults $(FITS)/defaults.json --out $(FITS)/report.html
	@echo "report: $(FITS)/report.html (numbers in $(FITS)/report.json, structures in $(FITS)/compare/compare.json)"
endif

# The base model only: fit every trial, classify, default sets and report of the base model.
fit: build
	$(BIN) check $(DATASET)
	$(BIN) fit $(DATASET) --out $(FITS)/base
	$(BIN) types $(DATASET) --fits $(FITS)/base
	$(BIN) defaults $(DATASET) --fits $(FITS)/base --out $(FITS)/base/defaults.json
	$(BIN) report $(DATASET) --fits $(FITS)/base --defaults $(FITS)/base/defaults.json --out $(FITS)/base/report.html
	@echo "report: $(FITS)/base/report.html"

# `make compare`: the same as `make run` (kept for the scripts that call it).
compare: run

# The property tests draw their cases from a fixed seed, so that a run (CI's included) is
# reproducible; `make test PROPTEST_RNG_SEED=<another u64>` explores other cases.
PROPTEST_RNG_SEED ?= 20261223
test:
	PROPTEST_RNG_SEED=$(PROPTEST_RNG_SEED) $(CARGO) test --release --all-targets

# The gates CI runs before the tests: formatting, clippy with warnings as errors (missing docs
# included), and no import circle among the library's modules.
lint:
	$(CARGO) fmt --check
	$(CARGO) clippy --release --all-targets -- -D warnings
	$(CARGO) clippy --release --features python --lib -- -D warnings
	python3 tools/modcycles.py src

bench:
	$(CARGO) bench

clean:
	$(CARGO) clean
