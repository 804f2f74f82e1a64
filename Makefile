# Two commands for a fresh machine with Python >= 3.11: `make run` and `make test`.
# Both create .venv and install the package (with its test extra) on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: run test bench figures docs clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "Python >= 3.11 is required, found " + sys.version.split()[0])'
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

run: $(STAMP)
	$(BIN)/ipoc-cosim run --out results

test: $(STAMP)
	$(BIN)/python -m pytest -q

# The figures the README shows live in docs/figures/ (results/ is git-ignored): the paper run's figures 2-6
# and the default sweep's heat map, regenerated here and copied over; tests/test_figures.py checks the first five.
FIGURES := fig2_cart_position fig3_cart_velocity fig4_pendulum_angle fig5_angular_velocity fig6_control_signal
figures: $(STAMP)
	$(BIN)/ipoc-cosim run --out results
	$(BIN)/ipoc-cosim sweep --out results/sweep --fresh --quiet
	mkdir -p docs/figures
	cp $(FIGURES:%=results/%.png) results/sweep/sweep_heatmap.png docs/figures/

# What docs/ and bench/README.md quote from a command: the tables of `ipoc-cosim run` (docs/design.md),
# docs/fmus.md and bench/README.md (tests check each against its command).
docs: $(STAMP)
	$(BIN)/python docs/generate.py

bench: $(STAMP)
	$(BIN)/python -m bench

clean:
	rm -rf build results .pytest_cache
