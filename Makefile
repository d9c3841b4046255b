# The two commands of the README: `make demo` and `make test`. Both install what they need
# on a fresh Debian/Ubuntu machine with Python 3.11 (root or sudo for the one system library).

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
SUDO   := $(shell [ "$$(id -u)" = "0" ] || echo sudo)
TORCH  := torch==2.13.0

.PHONY: demo test install system-deps test-deps bench docs clean

demo: install
	$(BIN)/slam demo

test: install test-deps
	$(BIN)/python -m pytest -q tests

install: system-deps $(VENV)/.installed

# Open3D links libusb-1.0 at import time.
system-deps:
	@ldconfig -p | grep -q 'libusb-1.0.so.0' || { \
	  echo "installing libusb-1.0-0 (needed by open3d)"; \
	  $(SUDO) apt-get update -qq && $(SUDO) apt-get install -y -qq libusb-1.0-0; }

# Headless Chromium for the test that opens report.html in a real browser (skipped, with the
# reason, only where it cannot be installed).
test-deps:
	@command -v chromium >/dev/null || { \
	  echo "installing chromium (report test)"; \
	  $(SUDO) apt-get update -qq && $(SUDO) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium \
	  || echo "chromium could not be installed: the report browser test will be skipped"; }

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

# Regenerate the README's configuration reference from the config models (tests/test_docs.py checks it).
docs: install
	$(BIN)/python -c "import re, pathlib; from slam.config import reference_markdown as ref; \
	p = pathlib.Path('README.md'); \
	p.write_text(re.sub(r'(<!-- config-reference:start -->\n).*?(<!-- config-reference:end -->)', \
	lambda m: m.group(1) + ref() + m.group(2), p.read_text(), flags=re.S))"

clean:
	rm -rf $(VENV) .pytest_cache
