# The two commands of the README: `make demo` and `make test`. Both install what they need
# on a fresh Debian/Ubuntu machine with Python 3.11 (root or sudo for the one system library).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
SUDO   := $(shell [ "$$(id -u)" = "0" ] || echo sudo)
TORCH  := torch==2.13.0

.PHONY: demo test install system-deps bench clean

demo: install
	$(BIN)/slam demo

test: install
	$(BIN)/python -m pytest -q tests

install: system-deps $(VENV)/.installed

# Open3D links libusb-1.0 at import time.
system-deps:
	@ldconfig -p | grep -q 'libusb-1.0.so.0' || { \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libusb-1.0-0; }

$(VENV)/.installed: pyproject.toml
	@[ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# The CPU build of torch first (an unpinned torch would pull a multi-GB CUDA build).
	$(BIN)/python -m pip install -q $(TORCH)
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $@

bench: install
	$(BIN)/python benchmarks/decode_throughput.py
	$(BIN)/python benchmarks/render_speed.py

clean:
	rm -rf $(VENV) .pytest_cache
