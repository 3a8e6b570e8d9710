# The README's two set-up commands are `make demo` and `make test`; both create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup demo test bench lint check clean sysdeps docs

setup: $(STAMP)

# open3d needs the system library libusb-1.0-0 at import time.
sysdeps:
	@if ! ldconfig -p 2>/dev/null | grep -q libusb-1.0.so.0; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0) >/dev/null; \
	  else \
	    echo "open3d needs libusb-1.0-0: run  sudo apt-get install -y libusb-1.0-0" >&2; exit 1; \
	  fi; \
	fi

$(STAMP): pyproject.toml | sysdeps
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: setup
	$(BIN)/follow demo --out out/demo --recordings recordings

test: setup
	$(BIN)/python -m pytest -q

# bench.live compares the control loop with cyclictest (rt-tests): the machine's own wake-up floor.
bench: setup
	@if ! command -v cyclictest >/dev/null && [ "$$(id -u)" = 0 ]; then \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq rt-tests) >/dev/null || true; \
	fi
	$(BIN)/python -m bench

lint: setup
	$(BIN)/ruff check follow cli tests bench
	$(BIN)/mypy

check: lint test

# docs/profiles.md is generated from follow/profile.py (tests/unit/test_profile_docs.py fails while it is stale).
docs: setup
	$(BIN)/python -m follow.profile_docs > docs/profiles.md.tmp && mv docs/profiles.md.tmp docs/profiles.md

clean:
	rm -rf out runs .pytest_cache .mypy_cache .ruff_cache
