# occufit: `make run` runs the main job on the shipped data, `make test` runs every test.
CARGO ?= cargo
BIN := target/release/occufit
DATASET ?= volunteer_data/seriesA-braking12-mismatched

.PHONY: build run compare test lint bench clean

build:
	$(CARGO) build --release

FITS := fits/$(notdir $(DATASET))

# Fit every trial, classify the occupants, make the default gain sets and the report.
run: build
	$(BIN) check $(DATASET)
	$(BIN) fit $(DATASET) --out $(FITS)
	$(BIN) types $(DATASET) --fits $(FITS)
	$(BIN) corridor $(DATASET) --out $(FITS)/corridors.csv
	$(BIN) defaults $(DATASET) --fits $(FITS) --out $(FITS)/defaults.json
	$(BIN) report $(DATASET) --fits $(FITS) --defaults $(FITS)/defaults.json --out $(FITS)/report.html
	@echo "report: $(FITS)/report.html (numbers in $(FITS)/report.json)"

# Let the data choose the body: fit the ladder of structures, then the default sets and the
# report of the chosen one (about a minute on 2 cores for the shipped braking series).
compare: build
	$(BIN) compare $(DATASET) --out $(FITS)/compare
	$(BIN) defaults $(DATASET) --compare $(FITS)/compare --out $(FITS)/compare/defaults.json
	$(BIN) report $(DATASET) --compare $(FITS)/compare --defaults $(FITS)/compare/defaults.json --out $(FITS)/compare/report.html
	@echo "report: $(FITS)/compare/report.html (structures in $(FITS)/compare/compare.json)"

test:
	$(CARGO) test --release --all-targets

# The gates CI runs before the tests: formatting, clippy with warnings as errors (missing docs
# included), and no import circle among the library's modules.
lint:
	$(CARGO) fmt --check
	$(CARGO) clippy --release --all-targets -- -D warnings
	python3 tools/modcycles.py src

bench:
	$(CARGO) bench

clean:
	$(CARGO) clean
