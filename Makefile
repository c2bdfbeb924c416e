# Two entry points; each creates its own virtual environment on first use.
VENV ?= .venv
PYTHON ?= python3
BIN := $(VENV)/bin

.PHONY: demo test bench clean chromium

$(BIN)/turncal: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $@

demo: $(BIN)/turncal
	$(BIN)/turncal demo --db $(VENV)/demo.sqlite

# Debian's Chromium for the dashboard's browser tests (tests/web), installed when missing.
chromium:
	@command -v chromium >/dev/null || { \
	  sudo=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); export DEBIAN_FRONTEND=noninteractive; \
	  $$sudo apt-get install -y -q chromium \
	  || { $$sudo apt-get update -q && $$sudo apt-get install -y -q chromium; }; }

test: $(BIN)/turncal chromium
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/pytest

bench: $(BIN)/turncal
	$(BIN)/python bench/bench_demo.py
	$(BIN)/python bench/bench_mtdata2.py
	$(BIN)/python bench/bench_can_imu.py
	$(BIN)/python bench/bench_api.py

clean:
	rm -rf $(VENV)
