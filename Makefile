# Two entry points; each creates its own virtual environment on first use.
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin

.PHONY: demo test check lint typecheck bench clean debian-packages

$(BIN)/turncal: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

demo: $(BIN)/turncal
	$(BIN)/turncal demo --db $(VENV)/demo.sqlite

# Debian packages the tests need, installed when missing: Chromium for the dashboard's
# browser tests (tests/web), poppler-utils (pdftotext, pdftoppm) for the PDF report tests.
debian-packages:
	@missing=""; \
	command -v chromium >/dev/null || missing="$$missing chromium"; \
	command -v pdftoppm >/dev/null || missing="$$missing poppler-utils"; \
	if [ -n "$$missing" ]; then \
	  sudo=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); export DEBIAN_FRONTEND=noninteractive; \
	  $$sudo apt-get install -y -q $$missing \
	  || { $$sudo apt-get update -q && $$sudo apt-get install -y -q $$missing; }; \
	fi

# mypy cannot follow the editable install's import hook, so it reads the sources through
# build/typecheck/turncal: links named as the installed packages are.
typecheck: $(BIN)/turncal
	@mkdir -p build/typecheck/turncal
	@for folder in client service drivers; do ln -sfn ../../../$$folder build/typecheck/turncal/$$folder; done
	$(BIN)/mypy

lint: $(BIN)/turncal
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

# Both test tiers, the wheel test among them.
test: $(BIN)/turncal debian-packages lint typecheck
	$(BIN)/pytest

# The fast tier only: unit and transcript tests, no processes, no browser.
check: $(BIN)/turncal lint typecheck
	$(BIN)/pytest -m "not system"

bench: $(BIN)/turncal
	$(BIN)/python bench/bench_demo.py
	$(BIN)/python bench/bench_mtdata2.py
	$(BIN)/python bench/bench_can_imu.py
	$(BIN)/python bench/bench_api.py
	$(BIN)/python bench/bench_api_lists.py
	$(BIN)/python bench/bench_report.py
	$(BIN)/python bench/bench_sim_bench.py
	$(BIN)/python bench/bench_samples.py
	$(BIN)/python bench/bench_raw_memory.py
	$(BIN)/python bench/bench_soak.py
	$(BIN)/python bench/bench_thermal.py

clean:
	rm -rf $(VENV)
